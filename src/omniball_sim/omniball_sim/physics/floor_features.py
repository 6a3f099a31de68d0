"""Ways to make the ball slip on purpose.

An obstacle that holds the platform, and a patch of floor with little grip. Both lie across
odom's x axis, so a path along x meets them at a known distance.

- **Obstacle**: a wall at x = ``obstacle_x``. A platform that reaches it is held: the wall's
  reaction stops every motion in +x (:meth:`PlatformSimulator.set_obstacle`), so rollers
  that keep pushing spin the ball on the floor. After ``obstacle_hold_time`` of contact it
  gives way (pushed aside, a door opening) and the platform rolls past it; backing away
  frees it at any time.
- **Low-friction patch**: between x = ``patch_start_x`` and ``patch_end_x`` the floor's μ_T
  is ``patch_traction`` (a wet or dusty floor); rolling off it restores the configured one.

Checked after every physics step (:meth:`Floor.after_step`), against the platform's pose.
"""

from __future__ import annotations

from dataclasses import dataclass

from omniball_common.parameter_spec import ParameterSpec

from omniball_sim.physics.platform_simulator import PlatformSimulator

#: The direction a wall across odom's x holds the platform from moving in (odom).
FORWARD = (1.0, 0.0)

FLOOR_FEATURE_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec('obstacle_x', 0.0, 'a wall across odom\'s x at this x holds the platform '
                  '(0: none)', 'm', -1000.0, 1000.0, runtime=True),
    ParameterSpec('obstacle_hold_time', 3.0, 'the wall gives way after holding the platform '
                  'this long (0: never)', 's', 0.0, 3600.0, runtime=True),
    ParameterSpec('patch_start_x', 0.0, 'the low-friction patch begins at this x in odom',
                  'm', -1000.0, 1000.0, runtime=True),
    ParameterSpec('patch_end_x', 0.0, 'the low-friction patch ends at this x in odom (equal '
                  'to patch_start_x: no patch)', 'm', -1000.0, 1000.0, runtime=True),
    ParameterSpec('patch_traction', 0.05, 'ball-floor friction coefficient μ_T on the patch',
                  '', 0.0, 3.0, runtime=True),
)
#: The names a node hosting the simulator hands to VirtualRobot.set_floor when they change.
FLOOR_FEATURE_NAMES = frozenset(spec.name for spec in FLOOR_FEATURE_PARAMETERS)


@dataclass(frozen=True)
class FloorLayout:
    """Where the obstacle and the patch are; x of 0 / an empty patch: none."""

    obstacle_x: float = 0.0
    obstacle_hold_time: float = 3.0
    patch_start_x: float = 0.0
    patch_end_x: float = 0.0
    patch_traction: float = 0.05

    @classmethod
    def from_values(cls, values: dict[str, object]) -> FloorLayout:
        return cls(*(float(values[spec.name]) for spec in FLOOR_FEATURE_PARAMETERS))


class Floor:
    """Applies a :class:`FloorLayout` to a simulator as the platform moves over it."""

    def __init__(self, layout: FloorLayout = FloorLayout()) -> None:
        self.layout = layout
        self._on_patch = False
        self._blocked = False
        self._contact_since: float | None = None
        self._given_way = False

    def after_step(self, simulator: PlatformSimulator) -> None:
        layout = self.layout
        low, high = sorted((layout.patch_start_x, layout.patch_end_x))
        on_patch = low < high and low <= simulator.x <= high
        if on_patch != self._on_patch:
            self._on_patch = on_patch
            simulator.set_traction_coefficient(layout.patch_traction if on_patch else None)
        touching = layout.obstacle_x != 0.0 and simulator.x >= layout.obstacle_x
        if not touching:
            self._contact_since = None
            self._given_way = False
        elif self._contact_since is None:
            self._contact_since = simulator.time
        elif layout.obstacle_hold_time > 0.0 and \
                simulator.time - self._contact_since >= layout.obstacle_hold_time:
            self._given_way = True
        blocked = touching and not self._given_way
        if blocked != self._blocked:
            self._blocked = blocked
            simulator.set_obstacle(FORWARD if blocked else None)

    def release(self, simulator: PlatformSimulator) -> None:
        """Take the features off the simulator (a new layout replaces this one)."""
        if self._on_patch:
            simulator.set_traction_coefficient(None)
        if self._blocked:
            simulator.set_obstacle(None)
