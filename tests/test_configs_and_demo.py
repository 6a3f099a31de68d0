"""Configuration files and README agree with the parameter tables, and the demo runs.

Configuration files agree with the parameter tables the nodes declare, the README lists
every parameter, every node keeps the tables' run-time rule, and the demo that `make run`
starts drives its path and reports.
"""

from __future__ import annotations

import re
import subprocess
import uuid

import pytest
import yaml
from rclpy.parameter import Parameter
from support import REPO, VENV_BIN

from omniball_driver.ros.demo import DEMO_PARAMETERS
from omniball_driver.ros.driver_node import DriverNode
from omniball_driver.ros.driver_parameters import DRIVER_PARAMETERS
from omniball_driver.shared_config import shared_config_path, with_shared_config
from omniball_dynamics.ros.dynamics_node import DynamicsNode
from omniball_dynamics.ros.dynamics_parameters import DYNAMICS_PARAMETERS
from omniball_kinematics.ros.cmd_vel_node import CmdVelNode
from omniball_kinematics.ros.cmd_vel_parameters import CMD_VEL_PARAMETERS
from omniball_sim.ros.sim_node import SIM_NODE_PARAMETERS, SimNode

TABLES = {
    'src/omniball_kinematics/config/cmd_vel_node.yaml': CMD_VEL_PARAMETERS,
    'src/omniball_driver/config/driver_node.yaml': DRIVER_PARAMETERS,
    'src/omniball_dynamics/config/dynamics_node.yaml': DYNAMICS_PARAMETERS,
    'src/omniball_sim/config/sim_node.yaml': SIM_NODE_PARAMETERS,
}
SUITE_TABLES = (CMD_VEL_PARAMETERS, DRIVER_PARAMETERS, DYNAMICS_PARAMETERS)
PARAMETER_TABLE_HEADER = '| name | default | unit | range | used by | set at run time | meaning |'


def parameters_of(path) -> dict:
    document = yaml.safe_load(path.read_text())
    assert list(document) == ['/**'], f'{path}: one `/**:` section'
    return document['/**']['ros__parameters']


@pytest.mark.parametrize('config', sorted(TABLES))
def test_package_config_succeeds_matching_its_node_table(config):
    values = parameters_of(REPO / config)
    specs = {spec.name: spec for spec in TABLES[config]}
    assert set(values) == set(specs), f'{config}: keys differ from the node table'
    for name, value in values.items():
        assert specs[name].reason_invalid(value) is None, f'{config}: {name}={value!r}'
        assert type(value) is type(specs[name].default), f'{config}: {name} type'


def test_node_tables_succeed_sharing_one_spec_per_parameter():
    # A parameter several nodes declare is one ParameterSpec object: one range, one default.
    by_name: dict[str, set[int]] = {}
    for table in (*TABLES.values(), DEMO_PARAMETERS):
        for spec in table:
            by_name.setdefault(spec.name, set()).add(id(spec))
    assert {name for name, specs in by_name.items() if len(specs) > 1} == set()


def test_shared_config_succeeds_covering_every_suite_parameter():
    values = parameters_of(shared_config_path())
    declared = {spec.name: spec for table in SUITE_TABLES for spec in table}
    assert set(values) == set(declared)
    for name, value in values.items():
        assert declared[name].reason_invalid(value) is None, f'{name}={value!r}'


def test_shared_config_succeeds_loading_first_and_staying_overridable():
    args = with_shared_config(['bringup', '--ros-args', '-p', 'control_rate:=200.0'])
    assert args[1:4] == ['--ros-args', '--params-file', str(shared_config_path())]
    assert args[-2:] == ['-p', 'control_rate:=200.0']   # later overrides win in rclpy
    assert with_shared_config(['bringup', '--ros-args', '--params-file', 'mine.yaml']) == \
        ['bringup', '--ros-args', '--params-file', 'mine.yaml']


def test_readme_succeeds_listing_every_parameter():
    readme = (REPO / 'README.md').read_text()
    listed = set(re.findall(r'^\| `(\w+)` \|', readme, flags=re.MULTILINE))
    declared = {spec.name for table in (*TABLES.values(),) for spec in table}
    assert declared - listed == set(), 'parameters missing from the README table'
    assert listed - declared - {spec.name for spec in DEMO_PARAMETERS} <= {
        'cmd_vel', 'roller_setpoints', 'joint_states', 'feedforward_torque',
        'feedforward_hold_torque', 'odom', 'traction_margin', 'sim', 'imu', 'cmd_vel_node',
        'driver_node', 'bringup', 'demo', 'dynamics_node', 'sim_node', 'validate',
        'check_drives', 'robot_description', 'driver_lifecycle_node'}
    # The parameter table's "set at run time" column is the specs' runtime rule.
    table = readme[readme.index(PARAMETER_TABLE_HEADER):].split('\n\n')[0].splitlines()[2:]
    cells = [[cell.strip() for cell in re.split(r'(?<!\\)\|', row)[1:-1]] for row in table]
    column = PARAMETER_TABLE_HEADER.split(' | ').index('set at run time')
    specs = {spec.name: spec for table in TABLES.values() for spec in table}
    assert {row[0].strip('`'): row[column] for row in cells} == {
        name: 'yes' if spec.runtime else 'no' for name, spec in specs.items()}


def test_readme_ranges_succeed_as_values_the_nodes_take():
    # A range printed rounded outwards (π/3 as 1.0472) names a bound the node refuses: every
    # printed end must itself be accepted by the parameter's spec.
    readme = (REPO / 'README.md').read_text()
    table = readme[readme.index(PARAMETER_TABLE_HEADER):].split('\n\n')[0].splitlines()[2:]
    specs = {spec.name: spec for table in TABLES.values() for spec in table}
    checked = 0
    for row in table:
        cells = [cell.strip() for cell in re.split(r'(?<!\\)\|', row)[1:-1]]
        bounds = re.fullmatch(r'\[(\S+), (\S+)\]', cells[3])
        if not bounds:
            continue
        spec = specs[cells[0].strip('`')]
        for end in bounds.groups():
            value = float(end) if isinstance(spec.default, float) else int(float(end))
            if isinstance(spec.default, list):
                value = [value] * (spec.length or 1)
            assert spec.reason_invalid(value) is None, (spec.name, cells[3])
            checked += 1
    assert checked > 40


def test_nodes_succeed_keeping_one_run_time_rule(ros):
    # Every node takes a set of each run-time parameter it declares (its current value: the
    # node reapplies it) and refuses every other one with the same reason.
    virtual = [Parameter('can_interface', value='virtual')]
    nodes = {
        CmdVelNode(context=ros.context): CMD_VEL_PARAMETERS,
        DriverNode(context=ros.context, parameter_overrides=virtual): DRIVER_PARAMETERS,
        DynamicsNode(context=ros.context): DYNAMICS_PARAMETERS,
        SimNode(context=ros.context, parameter_overrides=virtual + [Parameter(
            'can_channel', value=f'rule-{uuid.uuid4().hex[:8]}')]): SIM_NODE_PARAMETERS,
    }
    for node, table in nodes.items():
        ros.add(node)
        for spec in table:
            current = node.get_parameter(spec.name).value
            result = node.set_parameters([Parameter(spec.name, value=current)])[0]
            if spec.runtime:
                assert result.successful, (node.get_name(), spec.name, result.reason)
            else:
                assert not result.successful, (node.get_name(), spec.name)
                assert result.reason == (f'{spec.name}: read once at start; restart '
                                         f'{node.get_name()} to change')


def test_demo_succeeds_driving_its_path_and_writing_the_plot(ros, tmp_path):
    plot = tmp_path / 'demo.png'
    # The reference path shrunk to 1.5 m keeps the run short; every leg is still driven.
    result = subprocess.run(
        [str(VENV_BIN / 'demo'), '--ros-args', '-p', f'demo_output:={plot}',
         '-p', 'demo_path_length:=1.5'],
        env=ros.env(), capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'demo: done. path 1.50 m' in result.stdout
    match = re.search(r'odometry vs ground truth: max (\S+) m \((\S+) % of the path\)',
                      result.stdout)
    assert match and float(match.group(2)) < 2.0, result.stdout
    assert plot.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    # Shut down as Ctrl-C would: drives disabled before the bus closed.
    assert 'SWITCH ON DISABLED, node 0x02 SWITCH ON DISABLED; bus closed' in result.stderr
