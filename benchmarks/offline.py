"""Benchmarks of the libraries alone (no ROS).

Simulator real-time factor, kinematics throughput.
"""

from __future__ import annotations

import time

import numpy as np

from omniball_common.parameter_spec import ROLLER_ANGLE, ROLLER_RADIUS
from omniball_kinematics.roller_kinematics import RollerKinematics
from omniball_sim.physics.platform_simulator import PlatformSimulator
from omniball_sim.physics.simulator_records import SimulatorConfig

from benchmarks import stats

#: The embedded simulator's step (VirtualRobot's physics_step).
PHYSICS_STEP = 0.001
BATCH = 1_000_000
SCALAR_CALLS = 200_000


def simulator_rtf(repeats: int, seconds: float) -> dict[str, object]:
    """Step a PlatformSimulator as fast as it can: simulated seconds per wall second.

    Both drives track a roller speed that makes the platform cruise diagonally, so the
    motors, velocity loops, rolling contact and pose integration all do their work.
    """
    factors = []
    for _ in range(repeats):
        simulator = PlatformSimulator(SimulatorConfig())
        simulator.set_roller_speed_targets(20.0, 5.0)
        for _ in range(200):          # past the start-up transient
            simulator.step(PHYSICS_STEP)
        steps = 0
        start = time.perf_counter()
        while time.perf_counter() - start < seconds:
            for _ in range(100):
                simulator.step(PHYSICS_STEP)
            steps += 100
        factors.append(steps * PHYSICS_STEP / (time.perf_counter() - start))
    return {'rtf': stats.median(factors), 'rtf_per_run': factors,
            'physics_step_s': PHYSICS_STEP, 'runs': repeats}


def kinematics_throughput(repeats: int) -> dict[str, object]:
    """Twists per second through RollerKinematics.

    Vectorised (N, 2) batches, and the scalar form the nodes use per message.
    """
    kinematics = RollerKinematics(ROLLER_RADIUS.default, ROLLER_ANGLE.default)
    rng = np.random.default_rng(7)
    twists = rng.uniform(-3.0, 3.0, size=(BATCH, 2))
    inverse, forward = [], []
    for _ in range(repeats):
        start = time.perf_counter()
        speeds = kinematics.roller_speeds(twists)
        middle = time.perf_counter()
        kinematics.body_velocity(speeds)
        end = time.perf_counter()
        inverse.append(BATCH / (middle - start))
        forward.append(BATCH / (end - middle))
    scalar = []
    pairs = twists[:SCALAR_CALLS].tolist()
    for _ in range(repeats):
        start = time.perf_counter()
        for vx, vy in pairs:
            kinematics.roller_speeds_scalar(vx, vy)
        scalar.append(SCALAR_CALLS / (time.perf_counter() - start))
    return {'inverse_per_s': stats.median(inverse), 'forward_per_s': stats.median(forward),
            'scalar_inverse_per_s': stats.median(scalar), 'batch': BATCH, 'runs': repeats}
