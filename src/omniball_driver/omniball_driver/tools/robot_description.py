"""The platform as a URDF (robot_state_publisher, rviz), from the parameters' own values.

``base_link`` is the platform reference point R of Fig. 6 (REP 105's base frame); the four
passive casters sit at (±m_a, ±m_b, l_b) as Eq. 1–4 place their frames, the active ball
touches the floor at O, l_a below R. The two rollers touch the ball from above; each joint
turns its roller about the axis at right angles to the direction it drives the ball in,
which is the column of J for that roller (DESIGN §2): roller 1 drives along
(cos α, −sin α), roller 2 along (cos α, sin α), so their joint frames are the body frame
turned by −α and +α. The file shipped in share/omniball_driver/urdf is this module's output
for the defaults; a launch with another parameter file makes its own.

    robot_description [PARAMETER_FILE] > omniball.urdf

A geometry value the nodes would refuse (out of its range, not finite, not a floating-point
number) is refused here too, with the same reason: a description drawn from it would show
a robot other than the one the nodes drive. Exit status 2 for such a value, or for a file
that cannot be read or is no ROS parameter file.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from xml.etree import ElementTree

import yaml

from omniball_common.joint_message import JOINT_NAMES
from omniball_common.parameter_spec import GEOMETRY_PARAMETERS, ParameterSpec, defaults
from omniball_dynamics.imu_frame import IMU_MOUNTING_PARAMETERS, ImuMounting
from omniball_kinematics.sheth_uicker_frames import CASTER_LAYOUT, PlatformGeometry

#: Table 1: the platform's footprint [m].
FOOTPRINT = (0.705, 0.55)
BODY_THICKNESS = 0.04
#: Where on the ball the rollers touch it: this far above its equator [rad].
ROLLER_CONTACT_ELEVATION = math.pi / 4
ROLLER_WIDTH = 0.03
#: Roller i drives the ball along the body x axis turned by this sign × α.
ROLLER_TURN = {1: -1.0, 2: +1.0}


EXIT_REFUSED = 2


class ParameterFileError(ValueError):
    """A parameter file that gives no description.

    Unreadable, no ROS parameter file, or a geometry value out of its spec. The message is one
    line, for the user.
    """


def _range(spec: ParameterSpec) -> str:
    return f'[{spec.minimum:g}, {spec.maximum:g}] {spec.unit}'.rstrip()


def _reason_refused(spec: ParameterSpec, value: object) -> str | None:
    """Why a node would refuse ``value`` for the floating-point parameter ``spec``.

    rclpy types a parameter by its default and refuses an override of another type, an
    integer included: ``roller_radius: 1`` leaves the nodes on the default.
    """
    if type(value) is int:
        return f'{value} is an integer, and the nodes take a floating-point number ' \
            f'(write {value}.0)'
    if type(value) is not float:
        return f'{value!r} is not a number'
    return spec.reason_invalid(value)


def _parameters_in(path: Path) -> dict[str, object]:
    """Every ``ros__parameters`` entry of the file, later sections overriding earlier ones.

    :raises ParameterFileError: the file cannot be read, does not parse, or is shaped
        otherwise than ``<node or /**>: {ros__parameters: {name: value}}``.
    """
    try:
        document = yaml.safe_load(path.read_text())
    except OSError as error:
        raise ParameterFileError(f'{path}: {error.strerror}') from error
    except UnicodeDecodeError as error:
        raise ParameterFileError(f'{path}: not a text file ({error.reason})') from error
    except yaml.MarkedYAMLError as error:
        # Its str() spans several lines with a quote of the file; the problem and where are
        # the one line the user needs.
        raise ParameterFileError(f'{path}: not YAML: line {error.problem_mark.line + 1}: '
                                 f'{error.problem}') from error
    if document is None:
        return {}
    if not isinstance(document, dict):
        raise ParameterFileError(f'{path}: not a ROS parameter file: its top level is a '
                                 f'{type(document).__name__}, not node names (such as /**)')
    values = {}
    for node, section in document.items():
        parameters = section.get('ros__parameters', {}) if isinstance(section, dict) else None
        if not isinstance(parameters, dict):
            raise ParameterFileError(f'{path}: not a ROS parameter file: {node} holds no '
                                     'ros__parameters mapping')
        values.update(parameters)
    return values


@dataclass(frozen=True)
class Dimensions:
    """What the description is drawn from: the geometry parameters and Fig. 6's frames."""

    roller_radius: float = defaults(GEOMETRY_PARAMETERS)['roller_radius']
    roller_angle: float = defaults(GEOMETRY_PARAMETERS)['roller_angle']
    ball_radius: float = defaults(GEOMETRY_PARAMETERS)['ball_radius']
    frames: PlatformGeometry = field(default_factory=PlatformGeometry)
    #: Where imu_link is (REP 145): the IMU parameters' mounting.
    imu: ImuMounting = field(default_factory=ImuMounting)

    @classmethod
    def from_parameter_file(cls, path: str | Path) -> Dimensions:
        """Return the geometry parameters of a ROS parameter file.

        Those it does not set keep their defaults.

        :raises ParameterFileError: see :func:`_parameters_in`, or a geometry value the
            nodes would refuse, named with its value and range.
        """
        values = _parameters_in(Path(path))
        chosen = {}
        for spec in GEOMETRY_PARAMETERS + IMU_MOUNTING_PARAMETERS:
            if spec.name not in values:
                continue
            reason = _reason_refused(spec, values[spec.name])
            if reason:
                raise ParameterFileError(f'{path}: {spec.name} refused: {reason}; its range '
                                         f'is {_range(spec)}')
            chosen[spec.name] = values[spec.name]
        mounting = {**defaults(IMU_MOUNTING_PARAMETERS), **{
            name: value for name, value in chosen.items() if name.startswith('imu_')}}
        geometry = {name: value for name, value in chosen.items()
                    if not name.startswith('imu_')}
        return cls(**geometry, imu=ImuMounting.from_values(mounting))


def _vector(*values: float) -> str:
    return ' '.join(f'{value:.6g}' for value in values)


def _link(robot: ElementTree.Element, name: str, shape: str, size: dict[str, float | str],
          xyz: tuple[float, float, float] = (0.0, 0.0, 0.0),
          rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
    """Add a link whose visual and collision are the same ``shape`` (box, sphere, cylinder)."""
    link = ElementTree.SubElement(robot, 'link', name=name)
    attributes = {key: value if isinstance(value, str) else f'{value:.6g}'
                  for key, value in size.items()}
    for part in ('visual', 'collision'):
        element = ElementTree.SubElement(link, part)
        ElementTree.SubElement(element, 'origin', xyz=_vector(*xyz), rpy=_vector(*rpy))
        ElementTree.SubElement(ElementTree.SubElement(element, 'geometry'), shape, attributes)


def _joint(robot: ElementTree.Element, name: str, kind: str, child: str,
           xyz: tuple[float, float, float], yaw: float = 0.0, roll: float = 0.0,
           axis: tuple[float, float, float] | None = None) -> None:
    joint = ElementTree.SubElement(robot, 'joint', name=name, type=kind)
    ElementTree.SubElement(joint, 'parent', link='base_link')
    ElementTree.SubElement(joint, 'child', link=child)
    ElementTree.SubElement(joint, 'origin', xyz=_vector(*xyz), rpy=_vector(roll, 0.0, yaw))
    if axis is not None:
        ElementTree.SubElement(joint, 'axis', xyz=_vector(*axis))


def robot_description(dimensions: Dimensions = Dimensions(),
                      source: str = "the parameters' defaults") -> str:
    """Return the URDF text.

    ``source`` says in its header comment where the dimensions came from.
    """
    d = dimensions
    frames = d.frames
    robot = ElementTree.Element('robot', name='omniball')
    # The ball touches the floor at O (l_a below R); it turns freely, so its joint is fixed:
    # what it does shows in /odom, not in the joint states.
    ball_centre = (0.0, 0.0, frames.l_a + d.ball_radius)
    reach = d.ball_radius + d.roller_radius
    roller_height = ball_centre[2] + reach * math.sin(ROLLER_CONTACT_ELEVATION)
    # The body plate sits on top of the rollers.
    _link(robot, 'base_link', 'box', {'size': _vector(*FOOTPRINT, BODY_THICKNESS)},
          xyz=(0.0, 0.0, roller_height + d.roller_radius + BODY_THICKNESS / 2))
    _link(robot, 'ball', 'sphere', {'radius': d.ball_radius})
    _joint(robot, 'ball_joint', 'fixed', 'ball', ball_centre)
    for roller, joint_name in enumerate(JOINT_NAMES, start=1):
        yaw = ROLLER_TURN[roller] * d.roller_angle
        # Behind the ball along its drive direction, touching it from above.
        horizontal = -reach * math.cos(ROLLER_CONTACT_ELEVATION)
        centre = (horizontal * math.cos(yaw), horizontal * math.sin(yaw), roller_height)
        link = f'roller_{roller}'
        # A cylinder's axis is its z: rolled a quarter turn, it lies along the joint axis y.
        _link(robot, link, 'cylinder', {'radius': d.roller_radius, 'length': ROLLER_WIDTH},
              rpy=(math.pi / 2, 0.0, 0.0))
        _joint(robot, joint_name, 'continuous', link, centre, yaw=yaw, axis=(0.0, 1.0, 0.0))
    caster_radius = frames.l_b - frames.l_a
    for caster, (yaw, sign_x, sign_y) in CASTER_LAYOUT.items():
        link = f'caster_{caster}'
        _link(robot, link, 'sphere', {'radius': caster_radius})
        _joint(robot, f'caster_{caster}_joint', 'fixed', link,
               (sign_x * frames.m_a, sign_y * frames.m_b, frames.l_b), yaw=yaw)
    ElementTree.SubElement(robot, 'link', name='imu_link')
    _joint(robot, 'imu_joint', 'fixed', 'imu_link', (d.imu.x, d.imu.y, d.imu.z), yaw=d.imu.yaw)
    ElementTree.indent(robot)
    return (f'<?xml version="1.0"?>\n<!-- Generated by omniball_driver.tools.robot_description '
            f'from {source}: do not edit. -->\n'
            + ElementTree.tostring(robot, encoding='unicode') + '\n')


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog='robot_description',
        description='Write the URDF of the platform, sized by the geometry parameters '
        f'({", ".join(spec.name for spec in GEOMETRY_PARAMETERS)}) of a ROS parameter file, '
        'to stdout.',
        epilog='exit status: 0 written, 2 an argument, the file or a value in it refused')
    parser.add_argument('parameter_file', nargs='?', type=Path,
                        help="a ROS parameter file (as omniball.yaml); without it, the "
                        "parameters' defaults")
    args = parser.parse_args(argv)
    if args.parameter_file is None:
        sys.stdout.write(robot_description())
        return 0
    try:
        dimensions = Dimensions.from_parameter_file(args.parameter_file)
    except ParameterFileError as error:
        print(f'robot_description: {error}', file=sys.stderr)
        return EXIT_REFUSED
    sys.stdout.write(robot_description(dimensions, args.parameter_file.name))
    return 0


if __name__ == '__main__':
    sys.exit(main())
