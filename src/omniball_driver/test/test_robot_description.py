"""The robot description: its joints are the driver's, its dimensions the parameters'.

Parsed with urdf_parser_py (what robot_state_publisher's users parse it with in Python), and
compared with values derived apart from the generator: the roller Jacobian of the
kinematics library says in which direction each roller drives the ball.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from urdf_parser_py.urdf import URDF

from omniball_common.parameter_spec import GEOMETRY_PARAMETERS, defaults
from omniball_driver.tools.robot_description import (Dimensions, ParameterFileError, main,
                                                     robot_description)
from omniball_kinematics.roller_kinematics import roller_jacobian
from omniball_kinematics.sheth_uicker_frames import PlatformGeometry

PACKAGE = Path(__file__).resolve().parents[1]
SHIPPED = PACKAGE / 'urdf' / 'omniball.urdf'
SHARED_CONFIG = PACKAGE / 'config' / 'omniball.yaml'
GEOMETRY = defaults(GEOMETRY_PARAMETERS)


def joints(robot: URDF) -> dict:
    return {joint.name: joint for joint in robot.joints}


def links(robot: URDF) -> dict:
    return {link.name: link for link in robot.links}


def test_shipped_description_succeeds_matching_the_generator():
    # The installed file is what the generator makes of the defaults: it cannot drift.
    assert SHIPPED.read_text() == robot_description()


def test_rollers_succeed_turning_about_the_axes_the_kinematics_says():
    robot = URDF.from_xml_string(SHIPPED.read_text())
    by_name = joints(robot)
    jacobian = roller_jacobian(GEOMETRY['roller_radius'], GEOMETRY['roller_angle'])
    for column, name in enumerate(('roller_1_joint', 'roller_2_joint')):
        joint = by_name[name]
        assert joint.type == 'continuous' and joint.parent == 'base_link'
        # The joint frame's x is the direction J's column drives the ball in, and the roller
        # turns about the horizontal axis at right angles to it (the frame's y).
        drive = jacobian[:, column] / np.linalg.norm(jacobian[:, column])
        yaw = joint.origin.rpy[2]
        assert (math.cos(yaw), math.sin(yaw)) == pytest.approx(tuple(drive), abs=1e-5)
        assert joint.axis == [0.0, 1.0, 0.0]
    # ±α: roller 1 at −π/4, roller 2 at +π/4 with the default roller_angle.
    assert by_name['roller_1_joint'].origin.rpy[2] == pytest.approx(-math.pi / 4, abs=1e-5)
    assert by_name['roller_2_joint'].origin.rpy[2] == pytest.approx(math.pi / 4, abs=1e-5)


def test_bodies_succeed_sized_by_the_parameters():
    robot = URDF.from_xml_string(SHIPPED.read_text())
    by_link = links(robot)
    assert by_link['ball'].visual.geometry.radius == pytest.approx(GEOMETRY['ball_radius'])
    for roller in ('roller_1', 'roller_2'):
        assert by_link[roller].visual.geometry.radius == pytest.approx(GEOMETRY['roller_radius'])
    # Four casters at (±m_a, ±m_b, l_b) of Fig. 6 (Eq. 1–4), one each quadrant.
    frames = PlatformGeometry()
    positions = {tuple(round(v, 6) for v in joints(robot)[f'caster_{n}_joint'].origin.xyz)
                 for n in range(1, 5)}
    assert positions == {(sx * frames.m_a, sy * frames.m_b, frames.l_b)
                         for sx in (1, -1) for sy in (1, -1)}
    # The ball stands on the floor at O, l_a below base_link: its centre one radius above.
    ball = joints(robot)['ball_joint'].origin.xyz
    assert ball[2] - GEOMETRY['ball_radius'] == pytest.approx(frames.l_a)


def test_parameter_file_succeeds_resizing_the_description(tmp_path):
    assert Dimensions.from_parameter_file(SHARED_CONFIG) == Dimensions()
    config = tmp_path / 'big_rollers.yaml'
    config.write_text('/**:\n  ros__parameters:\n    roller_radius: 0.03\n'
                      '    roller_angle: 0.6\n')
    robot = URDF.from_xml_string(robot_description(Dimensions.from_parameter_file(config)))
    assert links(robot)['roller_1'].visual.geometry.radius == pytest.approx(0.03)
    assert joints(robot)['roller_2_joint'].origin.rpy[2] == pytest.approx(0.6)


@pytest.mark.parametrize('flag', ['-h', '--help'])
def test_help_succeeds_printing_the_usage(flag, capsys):
    # Before argparse, '--help' was opened as the parameter file: FileNotFoundError.
    with pytest.raises(SystemExit) as stopped:
        main([flag])
    assert stopped.value.code == 0
    assert capsys.readouterr().out.startswith('usage: robot_description [-h] [parameter_file]')


def parameter_file(tmp_path: Path, parameters: str) -> Path:
    path = tmp_path / 'robot.yaml'
    path.write_text(f'/**:\n  ros__parameters:\n{parameters}')
    return path


# Each case: the file's text (None: no such file), and what the one line must say. Ranges
# are the specs': roller_radius [0.001, 1] m, roller_angle [0.05, π/2 − 0.05] rad.
REFUSED_FILES = {
    'negative_radius': ('    roller_radius: -0.03\n', 'roller_radius refused: -0.03 is below '
                        'the minimum 0.001; its range is [0.001, 1] m'),
    'text_for_radius': ('    roller_radius: abc\n', "roller_radius refused: 'abc' is not a "
                        'number; its range is [0.001, 1] m'),
    # rclpy refuses an INTEGER override of a DOUBLE parameter: the nodes would keep 0.025.
    'integer_radius': ('    roller_radius: 1\n', 'roller_radius refused: 1 is an integer'),
    'angle_past_its_maximum': ('    roller_angle: 1.6\n', 'roller_angle refused: 1.6 is above '
                               'the maximum'),
    'nan_ball': ('    ball_radius: .nan\n', 'ball_radius refused: nan is not a finite number'),
}


@pytest.mark.parametrize('case', REFUSED_FILES)
def test_value_fails_refused_in_one_line_naming_it(case, tmp_path, capsys):
    parameters, expected = REFUSED_FILES[case]
    path = parameter_file(tmp_path, parameters)
    assert main([str(path)]) == 2
    output = capsys.readouterr()
    assert output.out == ''
    assert output.err.startswith(f'robot_description: {path}: {expected}')
    assert output.err.count('\n') == 1
    # The launch file reads the same way, and is refused the same way.
    with pytest.raises(ParameterFileError, match='refused'):
        Dimensions.from_parameter_file(path)


@pytest.mark.parametrize('text, expected', [
    (None, 'No such file or directory'),
    ('- roller_radius\n- 0.03\n', 'not a ROS parameter file: its top level is a list'),
    ('/**:\n  - 1\n', 'not a ROS parameter file: /** holds no ros__parameters mapping'),
    ('/**: [1\n', "not YAML: line 2: expected ',' or ']'"),
])
def test_file_fails_refused_in_one_line(text, expected, tmp_path, capsys):
    path = tmp_path / 'robot.yaml'
    if text is not None:
        path.write_text(text)
    assert main([str(path)]) == 2
    output = capsys.readouterr()
    assert output.out == ''
    assert output.err.startswith(f'robot_description: {path}: {expected}')
    assert output.err.count('\n') == 1


def test_parameter_file_succeeds_written_to_stdout(tmp_path, capsys):
    path = parameter_file(tmp_path, '    roller_radius: 0.03\n')
    assert main([str(path)]) == 0
    robot = URDF.from_xml_string(capsys.readouterr().out)
    assert links(robot)['roller_1'].visual.geometry.radius == pytest.approx(0.03)
