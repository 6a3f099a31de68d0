"""Each package is a pure library plus thin nodes.

Nothing outside ``<pkg>.ros`` may need rclpy, so the maths can be used and tested without ROS;
the packages depend on each other in one direction only; and each package's unit tests
(src/<pkg>/test/) stand on their own, without the system tests' helpers.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from xml.etree import ElementTree

import pytest
from support import REPO

PACKAGES = ('omniball_kinematics', 'omniball_dynamics', 'omniball_sim', 'omniball_driver')


def library_modules(package: str) -> list[str]:
    root = REPO / 'src' / package / package
    modules = []
    for path in sorted(root.rglob('*.py')):
        relative = path.relative_to(root.parent).with_suffix('')
        parts = list(relative.parts)
        if parts[1:2] == ['ros']:
            continue
        if parts[-1] == '__init__':
            parts.pop()
        modules.append('.'.join(parts))
    return modules


@pytest.mark.parametrize('package', PACKAGES)
def test_library_succeeds_importing_without_rclpy(package):
    modules = library_modules(package)
    script = ('import importlib, sys\n'
              f'for name in {modules!r}: importlib.import_module(name)\n'
              'leaked = sorted(m for m in sys.modules if m.split(".")[0] == "rclpy")\n'
              'print(leaked)\n'
              'sys.exit(1 if leaked else 0)')
    result = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, f'{package} library pulls in rclpy: {result.stdout}' \
                                   f'{result.stderr}'


#: What each package's library may import of the others: kinematics ← dynamics ← sim ←
#: driver, and in the driver only the adapter hosting the embedded simulator reaches the
#: simulator (its ROS layer, ros/, may as well).
ALLOWED = {
    'omniball_kinematics': set(),
    'omniball_dynamics': {'omniball_kinematics'},
    'omniball_sim': {'omniball_kinematics', 'omniball_dynamics'},
    'omniball_driver': {'omniball_kinematics', 'omniball_dynamics'},
}
SIMULATOR_ADAPTER = 'omniball_driver.embedded_simulator'


def imported_packages(path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module)
    return {name.split('.')[0] for name in names if name.startswith('omniball_')}


@pytest.mark.parametrize('package', PACKAGES)
def test_library_succeeds_importing_only_the_packages_below_it(package):
    root = REPO / 'src' / package / package
    wrong = {}
    for path in sorted(root.rglob('*.py')):
        module = '.'.join(path.relative_to(root.parent).with_suffix('').parts)
        allowed = ALLOWED[package] | {package}
        if package == 'omniball_driver' and ('.ros.' in module or module == SIMULATOR_ADAPTER):
            allowed = allowed | {'omniball_sim'}
        extra = imported_packages(path) - allowed
        if extra:
            wrong[module] = sorted(extra)
    assert wrong == {}, f'imports against the direction kinematics ← dynamics ← sim ← driver: ' \
                        f'{wrong}'


@pytest.mark.parametrize('package', PACKAGES)
def test_package_tests_succeed_without_the_system_tests_modules(package):
    # `colcon test` runs them from the package alone: nothing of tests/ may be needed.
    system_modules = {path.stem for path in (REPO / 'tests').glob('*.py')}
    used = {}
    for path in sorted((REPO / 'src' / package / 'test').glob('*.py')):
        tree = ast.parse(path.read_text())
        names = {alias.name.split('.')[0] for node in ast.walk(tree)
                 if isinstance(node, ast.Import) for alias in node.names}
        names |= {node.module.split('.')[0] for node in ast.walk(tree)
                  if isinstance(node, ast.ImportFrom) and node.module and not node.level}
        if names & system_modules:
            used[path.name] = sorted(names & system_modules)
    assert used == {}


#: The rosdep key of every module the packages import that is not of the standard library
#: nor of the package itself: ROS packages by their own name, Python libraries by the key
#: rosdistro gives them (canopen and rosbags have pip keys; urdf_parser_py is ROS's urdfdom_py). A
#: new import fails the test below until its key is entered here and in package.xml.
ROSDEP_KEYS = {
    **{name: name for name in (
        'rclpy', 'rcl_interfaces', 'builtin_interfaces', 'std_msgs', 'std_srvs',
        'geometry_msgs', 'sensor_msgs', 'nav_msgs', 'diagnostic_msgs', 'tf2_ros', 'launch',
        'launch_ros', 'ament_index_python', *PACKAGES)},
    'numpy': 'python3-numpy',
    'yaml': 'python3-yaml',
    'matplotlib': 'python3-matplotlib',
    'can': 'python3-can',
    'canopen': 'canopen-pip',
    'rosbags': 'python3-rosbags-pip',
    'pytest': 'python3-pytest',
    'urdf_parser_py': 'urdfdom_py',
}


def third_party_imports(paths) -> set[str]:
    """Return the top-level modules imported by ``paths``, with no stdlib or neighbour modules.

    Without the standard library's and modules beside the importing file (a test's own
    helpers).
    """
    names = set()
    for path in paths:
        tree = ast.parse(path.read_text())
        found = {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import)
                 for alias in node.names}
        found |= {node.module for node in ast.walk(tree)
                  if isinstance(node, ast.ImportFrom) and node.module and not node.level}
        local = {sibling.stem for sibling in path.parent.glob('*.py')}
        names |= {name.split('.')[0] for name in found} - local
    return names - set(sys.stdlib_module_names)


def declared(package_xml, tags: tuple[str, ...]) -> set[str]:
    root = ElementTree.parse(package_xml).getroot()
    return {element.text.strip() for tag in tags for element in root.iter(tag)}


@pytest.mark.parametrize('package', PACKAGES)
def test_package_xml_succeeds_declaring_exactly_what_the_package_imports(package):
    root = REPO / 'src' / package
    # setup.py is the build's own: ament_python brings setuptools.
    sources = [path for path in sorted(root.rglob('*.py')) if path.name != 'setup.py']
    tests = [path for path in sources if path.parent == root / 'test']
    imports = third_party_imports(set(sources) - set(tests)) - {package}
    test_imports = third_party_imports(tests) - {package}
    unknown = (imports | test_imports) - ROSDEP_KEYS.keys()
    assert unknown == set(), f'no rosdep key in ROSDEP_KEYS for {sorted(unknown)}'
    needed = {ROSDEP_KEYS[name] for name in imports}
    needed_by_tests = {ROSDEP_KEYS[name] for name in test_imports}
    run = declared(root / 'package.xml', ('depend', 'exec_depend'))
    test = declared(root / 'package.xml', ('test_depend',))
    # A module imported at run time (nodes, launch files) must be there at run time; one the
    # tests alone import is a test dependency. A declaration nothing imports is a dependency
    # no test keeps true.
    assert sorted(needed - run) == [], f'{package}: imported, not an exec_depend'
    assert sorted(needed_by_tests - run - test) == [], f'{package}: tests import, undeclared'
    assert sorted(run - needed) == [], f'{package}: exec_depend that nothing imports'
    assert sorted(test - needed_by_tests) == [], f'{package}: test_depend no test imports'
