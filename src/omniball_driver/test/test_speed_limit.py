"""driver_node's roller speed limit: scaled together, the direction kept, said once."""

from __future__ import annotations

import math

import pytest

from omniball_driver.controller.speed_limit import REFUSED_ABOVE, RollerSpeedLimit, scaled_to_limit
from omniball_kinematics.roller_kinematics import RollerKinematics


def test_speeds_within_the_limit_succeed_unchanged():
    assert scaled_to_limit([50.0, -20.0], 50.0) == (50.0, -20.0)
    assert scaled_to_limit([0.0, 0.0], 0.1) == (0.0, 0.0)


def test_speeds_above_the_limit_succeed_scaled_together():
    # 60 rad/s against 50: both × 50/60 = 0.8333: (60, −24) → (50, −20).
    assert scaled_to_limit([60.0, -24.0], 50.0) == pytest.approx((50.0, -20.0), abs=1e-12)
    # The faster roller may be either, and its sign is kept: (−3, 1.5) × 1/3 at 1 rad/s.
    assert scaled_to_limit([1.5, -3.0], 1.0) == pytest.approx((0.5, -1.0), abs=1e-12)


@pytest.mark.parametrize('sent, limit', [((150.0, 37.3), 50.0), ((-4999.9, 2.0), 0.1),
                                         ((7.0, 7.0), 3.3), ((123.456, -98.7), 77.7)])
def test_scaled_speeds_succeed_keeping_the_platform_direction_at_the_limit(sent, limit):
    scaled = scaled_to_limit(sent, limit)
    # At exactly the limit, never an ulp above it (a check downstream compares with >).
    assert max(abs(speed) for speed in scaled) == limit
    # The platform velocity J w only shrinks: its direction is the commanded one.
    kinematics = RollerKinematics(0.025, math.pi / 4)
    commanded = kinematics.body_velocity_scalar(*sent)
    driven = kinematics.body_velocity_scalar(*scaled)
    cross = commanded[0] * driven[1] - commanded[1] * driven[0]
    assert cross == pytest.approx(0.0, abs=1e-9 * math.hypot(*commanded) ** 2)
    assert commanded[0] * driven[0] + commanded[1] * driven[1] > 0.0


@pytest.mark.parametrize('sent', [(math.nan, 1.0), (0.0, math.inf), (REFUSED_ABOVE * 1.001, 0.0),
                                  (1e9, 0.0)])
def test_speeds_fail_refused_when_no_node_could_send_them(sent):
    # Beyond every max_roller_speed a node may be given (5000 rad/s), or not finite: a fault
    # of the sender, refused, never scaled into a motion at the limit.
    assert scaled_to_limit(sent, 50.0) is None
    assert RollerSpeedLimit().apply(sent, 50.0) is None


def test_limit_succeeds_saying_so_once_per_run_of_scaled_setpoints():
    limit = RollerSpeedLimit()
    runs = [limit.apply(speeds, 50.0) for speeds in
            ([60.0, 0.0], [70.0, 0.0], [1e9, 0.0], [80.0, 0.0], [10.0, 0.0], [60.0, 0.0])]
    # Scaled, scaled, refused (the run goes on), scaled, within, scaled again: said twice.
    assert [run is not None and run.announce for run in runs] == [True, False, False, False,
                                                                  False, True]
    assert runs[0].scale == pytest.approx(50.0 / 60.0)
    assert runs[4].scale == 1.0 and runs[4].speeds == (10.0, 0.0)
    assert limit.scaled_count == 4
    message = runs[0].message([60.0, 0.0], 50.0)
    assert message.startswith('roller setpoints (60.0, 0.0) rad/s above max_roller_speed 50.0 '
                              'rad/s: both scaled by 0.8333, the direction of travel kept')
