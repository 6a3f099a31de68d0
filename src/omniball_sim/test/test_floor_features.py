"""The floor's features on the simulator without CAN.

An obstacle that holds the platform while the rollers push (the ball spins), then gives way; a
low-friction patch on which the ball slips under an acceleration it grips through elsewhere.

Defaults: M = 11 kg, λ = 0.5, μ_T = 0.8: grip 0.8 × 0.5 × 11 × 9.80665 = 43.15 N; on the
patch (μ_T = 0.05) 2.70 N, so the platform gains at most 2.70 / 11 = 0.245 m/s² there.
0.5 m/s ahead is w1 = w2 = 0.5 / (√2 × 0.025) = 14.1421 rad/s.
"""

from __future__ import annotations

import math

import pytest

from omniball_sim.physics.floor_features import Floor, FloorLayout
from omniball_sim.physics.platform_simulator import ContactMode, PlatformSimulator

STEP = 0.001
CRUISE = 0.5 / (math.sqrt(2.0) * 0.025)


def run(sim: PlatformSimulator, floor: Floor, duration: float) -> None:
    for _ in range(round(duration / STEP)):
        sim.step(STEP)
        floor.after_step(sim)


def test_obstacle_succeeds_holding_the_platform_while_the_ball_spins_then_giving_way():
    sim = PlatformSimulator()
    floor = Floor(FloorLayout(obstacle_x=0.3, obstacle_hold_time=1.0))
    sim.set_roller_speed_targets(CRUISE, CRUISE)
    run(sim, floor, 1.0)         # up to speed, then at the wall (0.3 m at 0.5 m/s)
    assert sim.x == pytest.approx(0.3, abs=1e-3)
    assert sim.platform_velocity[0] == pytest.approx(0.0, abs=1e-9)
    assert sim.mode is ContactMode.SLIPPING
    # The drives hold the rollers' speed against the ball's kinetic friction.
    assert sim.roller_speeds == pytest.approx([CRUISE, CRUISE], rel=0.02)
    assert sim.traction_margin <= 0.0
    run(sim, floor, 0.5)         # still held
    assert sim.x == pytest.approx(0.3, abs=1e-3)
    run(sim, floor, 1.0)         # it gave way after 1 s of contact: rolling on, gripping
    assert sim.mode is ContactMode.ROLLING
    assert sim.platform_velocity[0] == pytest.approx(0.5, rel=0.02)
    assert sim.x > 0.5


def test_obstacle_succeeds_letting_the_platform_back_away():
    sim = PlatformSimulator()
    floor = Floor(FloorLayout(obstacle_x=0.1, obstacle_hold_time=0.0))
    sim.set_roller_speed_targets(CRUISE, CRUISE)
    run(sim, floor, 1.0)
    assert sim.x == pytest.approx(0.1, abs=1e-3)
    sim.set_roller_speed_targets(-CRUISE, -CRUISE)
    run(sim, floor, 1.0)
    assert sim.mode is ContactMode.ROLLING
    assert sim.x < 0.0


def test_patch_succeeds_making_the_ball_slip_until_the_platform_rolls_off_it():
    sim = PlatformSimulator()
    floor = Floor(FloorLayout(patch_start_x=-1.0, patch_end_x=0.05, patch_traction=0.05))
    sim.set_roller_speed_targets(CRUISE, CRUISE)
    run(sim, floor, 0.3)
    assert sim.mode is ContactMode.SLIPPING
    # The platform gains no more than the patch's grip allows: 0.245 m/s² × 0.3 s.
    assert sim.platform_velocity[0] <= 0.245 * 0.3 + 1e-3
    run(sim, floor, 2.0)         # 0.05 m at ≤ 0.245 m/s²: off the patch within 0.7 s
    assert sim.x > 0.05
    assert sim.mode is ContactMode.ROLLING
    assert sim.grip_limit == pytest.approx(43.15, abs=0.01)
