"""Declarative parameter tables shared by every omniball node (no ROS import).

Each node owns one tuple of :class:`ParameterSpec`; ``omniball_common.ros.parameters``
turns it into rclpy descriptors with ranges. A parameter has one spec wherever it is
declared: those that nodes of several packages declare are below, the others beside the
library code that takes its defaults from them (``PLATFORM_PARAMETERS`` in
``omniball_dynamics.platform_model``, ``MOTOR_PARAMETERS`` in ``omniball_sim.physics.dc_motor``,
…). Whether it may be set at run time is part of its spec (``runtime``), so the rule is the same
in every node that declares it.

The checks that rclpy descriptors cannot express (finiteness, string choices, integer-array
bounds) live in :meth:`ParameterSpec.reason_invalid`, so the same reason is given at start
and at ``ros2 param set``. A rule between parameters is a node's cross check, which returns
one :class:`Refusal` per broken rule, naming the parameters the rule involves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

Value = bool | int | float | str | list


@dataclass(frozen=True)
class ParameterSpec:
    """One parameter: its default fixes its type; bounds are inclusive.

    :param minimum: lower bound (numbers and every element of an integer array).
    :param maximum: upper bound, likewise.
    :param choices: allowed values of a string parameter; empty means any string.
    :param length: required length of an array parameter; None means any.
    :param runtime: it may be set while the node runs, and every node that declares it
        applies the new value at once; otherwise every node reads it once at start and
        refuses a change.
    """

    name: str
    default: Value
    description: str
    unit: str = ''
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] = field(default=())
    length: int | None = None
    runtime: bool = False

    def summary(self) -> str:
        """Return the description with unit, range, choices and when it may be set.

        As ``ros2 param describe`` shows it.
        """
        parts = [self.description]
        if self.unit:
            parts.append(f'[{self.unit}]')
        if self.minimum is not None or self.maximum is not None:
            parts.append(f'range [{self.minimum}, {self.maximum}]')
        if self.choices:
            parts.append('one of: ' + ', '.join(self.choices))
        if not self.runtime:
            parts.append('(read once at start)')
        return ' '.join(parts)

    def reason_invalid(self, value: Value) -> str | None:
        """Why ``value`` cannot be used for this parameter, or None when it can."""
        if isinstance(self.default, bool) or isinstance(self.default, str):
            if self.choices and value not in self.choices:
                return f'{value!r} is not one of {", ".join(self.choices)}'
            return None
        if isinstance(self.default, list):
            items = list(value)
            if self.length is not None and len(items) != self.length:
                return f'needs exactly {self.length} values, got {len(items)}'
            for item in items:
                reason = self._reason_out_of_range(item)
                if reason:
                    return f'element {reason}'
            return None
        return self._reason_out_of_range(value)

    def _reason_out_of_range(self, value: float) -> str | None:
        if isinstance(value, float) and not math.isfinite(value):
            return f'{value} is not a finite number'
        if self.minimum is not None and value < self.minimum:
            return f'{value} is below the minimum {self.minimum}'
        if self.maximum is not None and value > self.maximum:
            return f'{value} is above the maximum {self.maximum}'
        return None


@dataclass(frozen=True)
class Refusal:
    """One broken rule between parameters.

    :param names: every parameter the rule involves: at start, those of them that were
        overridden fall back to their defaults, and the other overrides are kept.
    :param reason: what is wrong and what would satisfy the rule, as the user is told.
    """

    names: tuple[str, ...]
    reason: str


def defaults(specs: tuple[ParameterSpec, ...]) -> dict[str, Value]:
    """Name → default value of a table."""
    return {spec.name: spec.default for spec in specs}


# -- Parameters that nodes of several packages declare --------------------------------------
# One spec each, here in the bottom package that every node's package depends on: one range
# and one default wherever the parameter is declared, and the libraries' defaults are these.

#: The roller geometry every node must agree on (DESIGN §1). R and r are not given in the
#: paper: 25 mm rollers on a 75 mm ball are assumptions sized for the 3 m/s of Table 1.
ROLLER_RADIUS = ParameterSpec('roller_radius', 0.025,
                              'radius R of each roller at its contact with the ball', 'm',
                              1e-3, 1.0)
ROLLER_ANGLE = ParameterSpec('roller_angle', math.pi / 4,
                             'inclination α of the rollers to the body x axis (π/4 in the '
                             'paper)', 'rad', 0.05, math.pi / 2 - 0.05)
BALL_RADIUS = ParameterSpec('ball_radius', 0.075, 'radius r of the active spherical wheel', 'm',
                            1e-3, 1.0)
GEOMETRY_PARAMETERS: tuple[ParameterSpec, ...] = (ROLLER_RADIUS, ROLLER_ANGLE, BALL_RADIUS)

#: cmd_vel_node limits its setpoints to it; driver_node refuses faster ones.
MAX_ROLLER_SPEED = ParameterSpec('max_roller_speed', 150.0,
                                 'speed limit of each roller: cmd_vel_node limits its setpoints '
                                 'to it, driver_node scales faster ones down to it, both rollers '
                                 'together', 'rad/s', 0.1, 5000.0, runtime=True)

#: The frames (REP 105) of the odometry and of the simulator's ground truth.
ODOM_FRAME = ParameterSpec('odom_frame', 'odom',
                           'fixed frame of the pose in odom and sim/ground_truth (REP 105)',
                           runtime=True)
BASE_FRAME = ParameterSpec('base_frame', 'base_link',
                           'frame of the platform: child frame of odom and sim/ground_truth '
                           '(REP 105)', runtime=True)
FRAME_PARAMETERS: tuple[ParameterSpec, ...] = (ODOM_FRAME, BASE_FRAME)


def frame_refusals(values: dict[str, Value]) -> list[Refusal]:
    """Return the rules on :data:`FRAME_PARAMETERS` every node that declares them applies.

    A pose needs a frame and a child frame (tf2 refuses an empty one), and two distinct ones.
    """
    names = (ODOM_FRAME.name, BASE_FRAME.name)
    if not values[ODOM_FRAME.name] or not values[BASE_FRAME.name]:
        return [Refusal(names, 'odom_frame and base_frame must not be empty')]
    if values[ODOM_FRAME.name] == values[BASE_FRAME.name]:
        return [Refusal(names, f'odom_frame and base_frame are both '
                               f'{values[ODOM_FRAME.name]!r}')]
    return []


#: The CAN bus of the two drives, as the driver opens it and the emulated drives sit on it.
CAN_INTERFACE = ParameterSpec('can_interface', 'socketcan',
                              'python-can interface; virtual: an in-process channel (the '
                              'driver runs its embedded simulator on one); omniball_local: '
                              'a channel between processes of this machine, no vcan needed '
                              '(driver_node and sim_node apart)')
CAN_CHANNEL = ParameterSpec('can_channel', 'can0',
                            'python-can channel (a SocketCAN interface name: can0, vcan0)')
CAN_BITRATE = ParameterSpec('can_bitrate', 1000000,
                            'bus bit rate, where the interface sets one (also the base of the '
                            'bus load)', 'bit/s', 10000, 1000000)
NODE_IDS = ParameterSpec('node_ids', [1, 2],
                         'CANopen node ids of the roller 1 and roller 2 drives', '', 1, 127,
                         length=2)
CAN_BUS_PARAMETERS: tuple[ParameterSpec, ...] = (CAN_INTERFACE, CAN_CHANNEL, CAN_BITRATE,
                                                 NODE_IDS)

#: The drive train as the drives see it (DESIGN §1, §4): the driver's unit conversion and
#: the simulated motors share it.
GEAR_RATIO = ParameterSpec('gear_ratio', 4.0, 'motor revolutions per roller revolution', '',
                           0.01, 1000.0)
ENCODER_INCREMENTS_PER_REV = ParameterSpec('encoder_increments_per_rev', 4096,
                                           'encoder increments per motor revolution (after '
                                           'quadrature)', '', 1, 2 ** 24)
RATED_TORQUE = ParameterSpec('rated_torque', 0.12,
                             'rated motor torque 0x6076 at the motor shaft, base of the '
                             'per-mille torques', 'N*m', 1e-4, 1000.0)
DRIVE_TRAIN_PARAMETERS: tuple[ParameterSpec, ...] = (GEAR_RATIO, ENCODER_INCREMENTS_PER_REV,
                                                     RATED_TORQUE)

#: Whether a node hands messages to the other nodes of its process directly
#: (omniball_common.ros.intra_process); named as rclcpp's NodeOptions option.
USE_INTRA_PROCESS_COMMS = ParameterSpec(
    'use_intra_process_comms', True,
    'hand messages to the nodes of the same process directly, besides publishing them over '
    'DDS for every other process')
