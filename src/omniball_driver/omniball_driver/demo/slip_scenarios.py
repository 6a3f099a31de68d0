"""Floors that make the simulated ball slip on purpose, by name.

The launch argument ``slip:=`` and ``demo --slip`` (``make run SLIP=``) read this one table.

Each scenario is a set of parameter values: the embedded simulator's floor features
(:mod:`omniball_sim.physics.floor_features`) placed on the demo path's first leg (2 m ahead along
odom's x at 0.5 m/s, from x = 0), and ``use_imu`` on, so that dynamics_node measures the
slip it then meets. On a real bus the floor values are the simulator's only and change
nothing.

- ``obstacle``: a wall at x = 1 m. The platform reaches it 2 s into the leg and is held
  for the leg's last 2 s while the rollers push on (1 m of roller travel it does not
  make); the wall gives way after 3 s of contact, during the pause that follows.
- ``patch``: μ_T = 0.05 from x = −0.5 m to 0.5 m, where the path starts: with the shared
  file's 11 kg, 0.05 × 0.5 × 11 kg × g = 2.70 N of grip, about 0.25 m/s² for the
  platform, so the start slips (the default 2 m/s² ramp needs 22 N) until the platform
  rolls off the patch and grips again. (A patch under the whole path keeps the ball
  slipping throughout, and the odometry then dead-reckons on the IMU alone for that long.)
"""

from __future__ import annotations

#: The parameter values of each scenario; ``none`` leaves the floor as configured.
SLIP_SCENARIOS: dict[str, dict[str, object]] = {
    'none': {},
    'obstacle': {'use_imu': True, 'obstacle_x': 1.0, 'obstacle_hold_time': 3.0},
    'patch': {'use_imu': True, 'patch_start_x': -0.5, 'patch_end_x': 0.5,
              'patch_traction': 0.05},
}


def ros_arguments(scenario: str) -> list[str]:
    """Give the scenario as ROS command-line arguments (``--ros-args -p name:=value …``).

    Empty for ``none``.

    :raises ValueError: for a name not in :data:`SLIP_SCENARIOS`.
    """
    if scenario not in SLIP_SCENARIOS:
        raise ValueError(f'slip must be one of {", ".join(SLIP_SCENARIOS)}, got {scenario!r}')
    values = SLIP_SCENARIOS[scenario]
    if not values:
        return []
    pairs = [('-p', f'{name}:={str(value).lower() if isinstance(value, bool) else value}')
             for name, value in values.items()]
    return ['--ros-args', *(item for pair in pairs for item in pair)]
