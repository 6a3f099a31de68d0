"""Each package is a pure library plus thin nodes.

Nothing outside ``<pkg>.ros`` may need rclpy, so the maths can be used and tested without ROS;
the packages depend on each other in one direction only; and each package's unit tests
(src/<pkg>/test/) stand on their own, without the system tests' helpers.
"""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
from xml.etree import ElementTree

import pytest
from support import REPO

PACKAGES = ('omniball_common', 'omniball_kinematics', 'omniball_dynamics', 'omniball_sim',
            'omniball_driver')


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


#: What each package's library may import of the others: common ← kinematics ← dynamics ←
#: sim ← driver, and in the driver only the adapter hosting the embedded simulator reaches
#: the simulator (its ROS layer, ros/, may as well).
ALLOWED = {
    'omniball_common': set(),
    'omniball_kinematics': {'omniball_common'},
    'omniball_dynamics': {'omniball_common', 'omniball_kinematics'},
    'omniball_sim': {'omniball_common', 'omniball_kinematics', 'omniball_dynamics'},
    'omniball_driver': {'omniball_common', 'omniball_kinematics', 'omniball_dynamics'},
}
SIMULATOR_ADAPTER = 'omniball_driver.bus.embedded_simulator'


def package_imports(path) -> set[str]:
    """Return the dotted omniball modules ``path`` imports (``from a import b`` as a.b too)."""
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module)
            names.update(f'{node.module}.{alias.name}' for alias in node.names
                         if alias.name.islower())
    return {name for name in names if name.startswith('omniball_')}


def imported_packages(path) -> set[str]:
    """Return the omniball packages ``path`` imports."""
    return {name.split('.')[0] for name in package_imports(path)}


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
    assert wrong == {}, f'imports against the direction common ← kinematics ← dynamics ← sim ← ' \
                        f'driver: {wrong}'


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


#: The folders of each package from the bottom up: a module imports from its own folder and
#: from folders of a lower rank, never from one beside or above it. The package's root
#: ``__init__`` (its public names, ``__all__``) is the one exception.
FOLDER_RANKS = {
    'omniball_common': {'': 0, 'ros': 1},
    'omniball_kinematics': {'': 0, 'ros': 1},
    'omniball_dynamics': {'': 0, 'identification': 1, 'ros': 2},
    'omniball_sim': {'': 0, 'firmware': 1, 'physics': 1, 'robot': 2, 'validation': 3,
                     'ros': 4},
    'omniball_driver': {'': 0, 'drive': 1, 'bus': 2, 'controller': 3, 'control_process': 4,
                        'demo': 4, 'tools': 4, 'ros': 5},
}


def _folder(module: str) -> str:
    """Return the folder of a dotted name inside its package ('' for the package's root).

    The name may go on past its module (``pkg.module.function``): a folder is a directory.
    """
    package, *rest = module.split('.')
    if rest and (REPO / 'src' / package / package / rest[0]).is_dir():
        return rest[0]
    return ''


@pytest.mark.parametrize('package', PACKAGES)
def test_folders_succeed_importing_only_their_own_and_lower_folders(package):
    root = REPO / 'src' / package / package
    ranks = FOLDER_RANKS[package]
    folders = {path.parent.name for path in root.rglob('*.py') if path.parent != root}
    assert folders <= set(ranks), f'{package}: folders without a rank: {folders - set(ranks)}'
    wrong = {}
    for path in sorted(root.rglob('*.py')):
        if path == root / '__init__.py':
            continue
        module = '.'.join(path.relative_to(root.parent).with_suffix('').parts)
        own = _folder(module)
        for imported in package_imports(path):
            if imported.split('.')[0] != package or (root / imported.split('.', 1)[-1]
                                                     .replace('.', '/')).is_dir():
                continue   # another package, or a folder itself (``from pkg.folder import m``)
            theirs = _folder(imported)
            if theirs != own and ranks[theirs] >= ranks[own]:
                wrong.setdefault(module, []).append(imported)
    assert wrong == {}, f'{package}: imports from a folder beside or above: {wrong}'


@pytest.mark.parametrize('package', PACKAGES)
def test_package_succeeds_naming_its_public_classes_in_all(package):
    module = importlib.import_module(package)
    assert module.__all__, f'{package} has no __all__'
    missing = [name for name in module.__all__ if not hasattr(module, name)]
    assert missing == []


#: The bottom package's modules: the protocol tables, the shared parameter specs, the joint
#: message rule, thread naming, shipped files and the ROS plumbing; nothing of the robot's
#: kinematics or dynamics.
COMMON_MODULES = {
    'cia301', 'cia402', 'joint_message', 'package_files', 'parameter_spec', 'thread_names',
    'ros/cached_wait_set_executor', 'ros/diagnostics', 'ros/executor', 'ros/intra_process',
    'ros/parameters', 'ros/process',
}
KINEMATICS_MODULES = {'command_limiter', 'reference_path', 'roller_kinematics',
                      'sheth_uicker_frames', 'ros/cmd_vel_messages', 'ros/cmd_vel_node',
                      'ros/cmd_vel_parameters'}


@pytest.mark.parametrize('package, expected', [('omniball_common', COMMON_MODULES),
                                               ('omniball_kinematics', KINEMATICS_MODULES)])
def test_bottom_packages_succeed_holding_what_their_names_say(package, expected):
    root = REPO / 'src' / package / package
    modules = {path.relative_to(root).with_suffix('').as_posix()
               for path in root.rglob('*.py') if path.stem != '__init__'}
    assert modules == expected


#: A module longer than this is doing more than one job (issue 23).
MAX_MODULE_LINES = 400


def test_modules_succeed_staying_within_400_lines():
    long = {str(path.relative_to(REPO)): count
            for path in sorted((REPO / 'src').glob('*/omniball_*/**/*.py'))
            if (count := len(path.read_text().splitlines())) > MAX_MODULE_LINES}
    assert long == {}


def _module_constants(path) -> dict[str, tuple[object, str]]:
    """Return the module-level UPPER_CASE names of ``path`` bound to a literal.

    Each with its value and its source text.
    """
    constants = {}
    source = path.read_text()
    for node in ast.parse(source).body:
        if isinstance(node, ast.Assign):
            targets, value = node.targets, node.value
        elif isinstance(node, ast.AnnAssign) and node.value is not None:
            targets, value = [node.target], node.value
        else:
            continue
        try:
            literal = ast.literal_eval(value)
        except ValueError:
            continue
        text = ast.get_source_segment(source, value)
        constants.update({target.id: (literal, text) for target in targets
                          if isinstance(target, ast.Name) and target.id.isupper()})
    return constants


def _protocol_value(value: object, text: str) -> bool:
    """Whether a constant is one of CANopen's numbers, written as the protocol writes them.

    An object index of the communication or the device profile, an SDO abort code, the PDO
    valid bit: in hexadecimal (or as bit 31), alone or in a tuple.
    """
    if isinstance(value, tuple):
        return bool(value) and all(_protocol_value(item, '0x') for item in value) and \
            '0x' in text
    return isinstance(value, int) and not isinstance(value, bool) and (
        text.startswith('0x') and (0x1000 <= value <= 0x1FFF or 0x6000 <= value <= 0x67FF or
                                   0x05030000 <= value <= 0x08000024) or
        text.replace(' ', '') == '1<<31')


def test_protocol_constants_succeed_being_defined_once():
    # Outside omniball_common a CANopen number defined again is a second copy the master and
    # the emulated drive could disagree on; a name defined twice is one as well.
    by_name, by_value = {}, {}
    for path in sorted((REPO / 'src').glob('*/omniball_*/**/*.py')):
        where = str(path.relative_to(REPO / 'src'))
        for name, (value, text) in _module_constants(path).items():
            by_name.setdefault(name, []).append((where, value))
            if _protocol_value(value, text) and not where.startswith('omniball_common/'):
                by_value.setdefault(where, []).append(name)
    twice = {name: places for name, places in by_name.items()
             if len(places) > 1 and len({repr(value) for _, value in places}) == 1}
    assert by_value == {}, f'CANopen numbers outside omniball_common: {by_value}'
    assert twice == {}, f'defined in more than one module: {twice}'
