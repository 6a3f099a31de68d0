"""The command-line tools as a new user meets them (issue 20, point 3 and 4).

Each installed executable that takes arguments answers ``--help``, and a bad argument gets one
line and exit status 2, never a traceback; check_drives reads its dictionaries before any bus.
"""

from __future__ import annotations

import os
import subprocess

import pytest
from support import REPO, VENV_BIN

from omniball_driver.tools import check_drives

#: The executables with arguments of their own (the nodes take ROS arguments only).
TOOLS = ('robot_description', 'check_drives', 'validate', 'demo', 'identify')


def run(tool: str, *args: str, domain_id: int, cwd=None) -> subprocess.CompletedProcess:
    """Return the installed executable as a user runs it.

    On the test's own domain, on loopback (conftest), should a demo get as far as starting its
    nodes. Each refusal below comes before any work: 60 s bounds a hang, not a run.
    """
    env = {**os.environ, 'ROS_DOMAIN_ID': str(domain_id)}
    return subprocess.run([str(VENV_BIN / tool), *args], capture_output=True, text=True,
                          timeout=60, cwd=cwd, env=env)


@pytest.mark.parametrize('tool', TOOLS)
@pytest.mark.parametrize('flag', ['--help', '-h'])
def test_help_succeeds_printing_the_usage(tool, flag, domain_id):
    # demo took '--help' for a ROS argument (UnknownROSArgsError) and robot_description
    # for its parameter file (FileNotFoundError).
    result = run(tool, flag, domain_id=domain_id)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith(f'usage: {tool} ')
    assert 'Traceback' not in result.stderr


def parameter_file(tmp_path, text: str):
    path = tmp_path / 'robot.yaml'
    path.write_text(text)
    return path


#: Per tool, bad arguments and a part of the one line that must say why. Before, each of
#: these ended in a traceback (or, for -0.03, in a URDF with a negative radius).
BAD_ARGUMENTS = {
    'robot_description': [
        (lambda tmp: [str(tmp / 'missing.yaml')], 'missing.yaml: No such file or directory'),
        (lambda tmp: [str(parameter_file(tmp, '/**:\n  ros__parameters:\n    roller_radius: '
                                              '-0.03\n'))],
         'roller_radius refused: -0.03 is below the minimum 0.001; its range is [0.001, 1] m'),
        (lambda tmp: [str(parameter_file(tmp, '/**:\n  ros__parameters:\n    roller_radius: '
                                              'abc\n'))],
         "roller_radius refused: 'abc' is not a number"),
        (lambda tmp: [str(parameter_file(tmp, '- 0.03\n'))], 'its top level is a list'),
    ],
    'check_drives': [
        (lambda tmp: ['--eds', str(tmp / 'missing.eds')], 'missing.eds'),
        (lambda tmp: ['--node-ids', '0'], "0 is outside 1..127"),
        (lambda tmp: ['--bitrate', 'fast'], "'fast' is not an integer"),
        # Before: OverflowError and 'cannot convert float NaN to integer' tracebacks.
        (lambda tmp: ['--sim', 'generic', '--master-timeout', '1e9'],
         '1000000000.0 is above the maximum 30.0 (master_timeout)'),
        (lambda tmp: ['--sim', 'generic', '--master-timeout', 'nan'],
         'nan is not a finite number (master_timeout)'),
        (lambda tmp: ['--master-timeout', '-1'], '-1.0 is below the minimum 0.0'),
    ],
    'validate': [
        (lambda tmp: ['--output-dir', str(parameter_file(tmp, ''))], 'a file, not a directory'),
        (lambda tmp: ['--output-dir', str(parameter_file(tmp, '') / 'figures')],
         'Not a directory'),
        (lambda tmp: ['--slope-max-deg', '95'], 'must lie in (0, 89) degrees'),
    ],
    'demo': [
        (lambda tmp: ['--ros-args', '--bogus'], "unknown ROS arguments ['--bogus']"),
        (lambda tmp: ['--ros-args', '--params-file', str(tmp / 'missing.yaml')],
         "Couldn't parse params file"),
        (lambda tmp: ['--ros-args', '-p', 'demo_output'], "Couldn't parse parameter override"),
        (lambda tmp: ['-p', 'demo_output:=x.png'], 'unrecognized arguments: -p'),
    ],
    'identify': [
        (lambda tmp: [], 'the following arguments are required: command'),
        (lambda tmp: ['fit', str(tmp / 'missing_bag')], 'missing_bag: no such file'),
    ],
}
CASES = [(tool, index) for tool, cases in BAD_ARGUMENTS.items() for index in range(len(cases))]


@pytest.mark.parametrize('tool, case', CASES)
def test_bad_argument_fails_in_one_line_with_status_2(tool, case, tmp_path, domain_id):
    arguments, reason = BAD_ARGUMENTS[tool][case]
    result = run(tool, *arguments(tmp_path), domain_id=domain_id, cwd=tmp_path)
    assert result.returncode == 2, result.stdout + result.stderr
    assert 'Traceback' not in result.stderr
    # The reason is the last line (argparse puts its usage line before it), naming the tool
    # (and its subcommand: "identify fit: ").
    last = result.stderr.splitlines()[-1]
    assert last.split(':')[0].split()[0] == tool and reason in last, result.stderr
    assert result.stdout == ''


def test_check_drives_fails_on_a_missing_dictionary_before_opening_the_bus(monkeypatch,
                                                                           tmp_path, capsys):
    # No bus here (no socketcan can0): before, the bus error was all the user saw.
    opened = []
    monkeypatch.setattr(check_drives, 'open_bus', lambda settings: opened.append(settings))
    missing = tmp_path / 'missing.eds'
    assert check_drives.main(['--eds', str(missing)]) == check_drives.EXIT_CANNOT_OPEN
    assert opened == []
    error = capsys.readouterr().err
    assert error.startswith('check_drives: ') and str(missing) in error
    assert error.count('\n') == 1


def test_tools_succeed_being_every_console_script_but_the_nodes():
    # The tools above are the console_scripts of the packages' setup.py with arguments of
    # their own; a new one must join TOOLS (and BAD_ARGUMENTS) or be a node. omniball_common
    # has no executable.
    scripts = set()
    for setup in sorted((REPO / 'src').glob('*/setup.py')):
        text = setup.read_text()
        if "'console_scripts': [" not in text:
            continue
        block = text[text.index("'console_scripts': ["):].split(']', 1)[0]
        scripts |= {line.split('=')[0].strip(" '") for line in block.splitlines()[1:]
                    if '=' in line}
    nodes = {name for name in scripts if name.endswith('node') or name == 'bringup'}
    assert scripts - nodes == set(TOOLS)


#: The node executables: ROS arguments only, checked before a node starts.
NODES = ('cmd_vel_node', 'driver_node', 'dynamics_node', 'sim_node', 'driver_lifecycle_node',
         'bringup')


@pytest.mark.parametrize('node', NODES)
def test_node_executables_succeed_answering_help_and_fail_in_one_line_on_bad_ros_arguments(
        node, tmp_path, domain_id):
    # Before, --help started the node (bringup: UnknownROSArgsError) and a bad ROS argument
    # ended in an rclpy traceback once the node began to come up.
    result = run(node, '--help', domain_id=domain_id)
    assert result.returncode == 0 and result.stdout.startswith(f'usage: {node} '), result
    for arguments, reason in ((['--ros-args', '--bogus'], "unknown ROS arguments ['--bogus']"),
                              (['--ros-args', '--params-file', str(tmp_path / 'missing.yaml')],
                               "Couldn't parse params file")):
        result = run(node, *arguments, domain_id=domain_id)
        assert result.returncode == 2 and 'Traceback' not in result.stderr, result.stderr
        last = result.stderr.splitlines()[-1]
        assert last.startswith(f'{node}: error: ') and reason in last, result.stderr
