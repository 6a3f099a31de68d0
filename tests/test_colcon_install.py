"""The workspace builds with colcon, installs what ros2 finds, and `colcon test` runs.

It builds as on a full Jazzy install, the install tree has what `ros2 run` and
`ros2 launch` look for (ament resource index, share/, lib/<pkg>/<exe>), and `colcon test`
runs each package's unit tests (src/<pkg>/test/).
"""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from sensor_msgs.msg import JointState
from support import REPO, VENV_BIN, Inbox, stop_process

PACKAGES = ('omniball_common', 'omniball_kinematics', 'omniball_dynamics', 'omniball_sim',
            'omniball_driver')
#: BUILD_TIMEOUT bounds the build; pytest-timeout counts the module fixture's setup into the
#: first test, so its backstop must outlast the build.
BUILD_TIMEOUT = 600
pytestmark = pytest.mark.timeout(BUILD_TIMEOUT + 300)
#: Bounds `colcon test` of the five packages' unit tests (about 10 s on the build machine).
TEST_TIMEOUT = 300


def declared_executables(package: str) -> list[str]:
    """console_scripts names read from the package's setup.py, without running it."""
    tree = ast.parse((REPO / 'src' / package / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values):
                if isinstance(key, ast.Constant) and key.value == 'console_scripts':
                    return [ast.literal_eval(e).split('=')[0].strip() for e in value.elts]
    return []   # a library package (omniball_common): nothing to run


@pytest.fixture(scope='module')
def install_tree(tmp_path_factory) -> Path:
    base = tmp_path_factory.mktemp('colcon')
    result = subprocess.run(
        [str(VENV_BIN / 'colcon'), '--log-base', str(base / 'log'), 'build',
         '--base-paths', str(REPO / 'src'), '--build-base', str(base / 'build'),
         '--install-base', str(base / 'install'), '--event-handlers', 'console_direct-'],
        cwd=base, capture_output=True, text=True, timeout=BUILD_TIMEOUT)
    assert result.returncode == 0, result.stdout + result.stderr
    return base / 'install'


def sourced_env(install: Path, extra: dict[str, str]) -> dict[str, str]:
    """Return what `source install/setup.bash` gives, read back from bash itself."""
    printed = subprocess.run(['bash', '-c', f'source {install}/setup.bash && env -0'],
                             capture_output=True, text=True, check=True,
                             env={**os.environ, **extra}).stdout
    return dict(item.split('=', 1) for item in printed.split('\0') if '=' in item)


@pytest.mark.parametrize('package', PACKAGES)
def test_install_tree_succeeds_with_ament_index_share_and_executables(install_tree, package):
    prefix = install_tree / package
    assert (prefix / 'share/ament_index/resource_index/packages' / package).is_file()
    assert (prefix / 'share' / package / 'package.xml').is_file()
    for config in (REPO / 'src' / package / 'config').glob('*.yaml'):
        assert (prefix / 'share' / package / 'config' / config.name).is_file()
    for launch in (REPO / 'src' / package / 'launch').glob('*.launch.py'):
        assert (prefix / 'share' / package / 'launch' / launch.name).is_file()
    for executable in declared_executables(package):
        path = prefix / 'lib' / package / executable
        assert path.is_file() and os.access(path, os.X_OK), path
    # The unit tests in src/<pkg>/test/ stay in the source tree.
    assert list(prefix.glob('lib/python*/site-packages/test')) == []
    assert list(prefix.glob(f'lib/python*/site-packages/{package}/test*')) == []


def test_ament_index_succeeds_resolving_packages_as_ros2_run_does(install_tree):
    env = sourced_env(install_tree, {})
    # ros2 run resolves <prefix>/lib/<pkg>/<exe> through ament_index_python.
    script = ('import sys; from ament_index_python.packages import get_package_prefix, '
              'get_package_share_directory as share\n'
              'for p in sys.argv[1:]: print(get_package_prefix(p), share(p))')
    result = subprocess.run([sys.executable, '-c', script, *PACKAGES], env=env,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.split('\n')
    for package, line in zip(PACKAGES, lines):
        prefix, share = line.split()
        assert Path(prefix) == install_tree / package
        assert Path(share) == install_tree / package / 'share' / package


def test_installed_executable_succeeds_publishing(install_tree, ros):
    env = sourced_env(install_tree, ros.env())
    executable = install_tree / 'omniball_kinematics/lib/omniball_kinematics/cmd_vel_node'
    share = install_tree / 'omniball_kinematics/share/omniball_kinematics'
    config = share / 'config/cmd_vel_node.yaml'
    # The installed copy of the package, not the editable source tree, must be the one run.
    where = subprocess.run([sys.executable, '-c',
                            'import omniball_kinematics; print(omniball_kinematics.__file__)'],
                           env=env, capture_output=True, text=True, timeout=60).stdout
    assert Path(where.strip()).is_relative_to(install_tree)
    process = subprocess.Popen([str(executable), '--ros-args', '--params-file', str(config)],
                               env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               text=True)
    try:
        setpoints = Inbox(ros.node('probe'), JointState, 'roller_setpoints')
        setpoints.wait_for(lambda m: len(m) >= 3, 20.0, 'roller_setpoints from the install tree')
    finally:
        output = stop_process(process)
    assert process.returncode == 0, output
    assert list(setpoints.last().name) == ['roller_1_joint', 'roller_2_joint']


def test_colcon_test_succeeds_running_each_package_s_tests(install_tree):
    base = install_tree.parent
    colcon = str(VENV_BIN / 'colcon')
    tested = subprocess.run(
        [colcon, '--log-base', str(base / 'log'), 'test', '--base-paths', str(REPO / 'src'),
         '--build-base', str(base / 'build'), '--install-base', str(install_tree),
         '--event-handlers', 'console_direct-', '--return-code-on-test-failure'],
        cwd=base, capture_output=True, text=True, timeout=TEST_TIMEOUT)
    assert tested.returncode == 0, tested.stdout + tested.stderr
    results = subprocess.run(
        [colcon, 'test-result', '--test-result-base', str(base / 'build'), '--all'],
        cwd=base, capture_output=True, text=True, timeout=60)
    assert results.returncode == 0, results.stdout          # non-zero on any failure
    for package in PACKAGES:
        # colcon leaves a one-error placeholder where pytest wrote no result.
        counts = re.search(rf'{package}/pytest\.xml: (\d+) tests, 0 errors, 0 failures',
                           results.stdout)
        assert counts and int(counts.group(1)) > 0, f'{package}: {results.stdout}'
