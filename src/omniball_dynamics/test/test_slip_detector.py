"""The slip detector on synthetic sensor data with a fixed seed.

No false slip with the ICM-42688-P's noise and a bias on a flat floor and on a 10° slope; a
blocked platform and a sliding one found in time; bad IMU input never taken for slip.

The IMU here is written from the definitions alone (not the simulator's model): the mean
acceleration over each 5 ms sample period plus g sin β u, a constant bias of
(0.15, −0.12) m/s² (within the ±20 mg = ±0.196 m/s² offset) that also walks at
1e-3 m/s²/√s, and white noise of 70 µg/√Hz × √200 Hz = 9.71e-3 m/s² per sample. The
rollers report at 100 Hz, 3 ms after an IMU sample, with 2 mm/s of white noise.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from omniball_dynamics.imu_frame import planar_gravity
from omniball_dynamics.slip_detector import FROZEN_SAMPLES, SlipConfig, SlipDetector
from omniball_dynamics.slip_status import ImuFault, SlipState

G = 9.80665
IMU_PERIOD_NS = 5_000_000
ROLLER_PERIOD_NS = 10_000_000
ROLLER_OFFSET_NS = 3_000_000
BIAS = np.array([0.15, -0.12])
NOISE = 70e-6 * G * math.sqrt(200.0)
START_NS = 1_000_000_000_000


class Rig:
    """Drives a detector with an IMU and rollers that see given motions.

    :param platform: t [s] → the platform's true velocity (base_link) [m/s].
    :param rollers: t [s] → J w [m/s]; by default the platform's (the ball grips).
    """

    def __init__(self, platform, rollers=None, slope=(0.0, 0.0), seed=1) -> None:
        self.platform = platform
        self.rollers = rollers or platform
        self.gravity = planar_gravity(slope[0], slope[1], 0.0)
        self.rng = np.random.default_rng(seed)
        self.bias = BIAS.copy()
        self.detector = SlipDetector(SlipConfig())
        self.now_ns = START_NS
        self.events: list[tuple[float, SlipState]] = []

    def seconds(self) -> float:
        return (self.now_ns - START_NS) * 1e-9

    def imu_sample(self) -> tuple[float, float]:
        t = self.seconds()
        mean = (np.asarray(self.platform(t)) - np.asarray(self.platform(t - 0.005))) / 0.005
        self.bias += self.rng.normal(0.0, 1e-3 * math.sqrt(0.005), 2)
        force = mean + self.gravity + self.bias + self.rng.normal(0.0, NOISE, 2)
        return float(force[0]), float(force[1])

    def run(self, duration: float, imu=None) -> None:
        """Advance ``duration`` seconds.

        ``imu`` replaces the IMU's sample (or None to drop it) when given: t → (fx, fy) | None.
        """
        end = self.now_ns + round(duration * 1e9)
        detector = self.detector
        while self.now_ns < end:
            self.now_ns += 1_000_000
            phase = (self.now_ns - START_NS) % ROLLER_PERIOD_NS
            if phase % IMU_PERIOD_NS == 0:
                force = self.imu_sample() if imu is None else imu(self.seconds())
                if force is not None:
                    if detector.check_imu((*force, G, 0.0, 0.0, 0.0)) is None:
                        detector.update_imu(self.now_ns, force, self.gravity, NOISE ** 2)
            if phase == ROLLER_OFFSET_NS:
                z = np.asarray(self.rollers(self.seconds())) + self.rng.normal(0.0, 0.002, 2)
                status = detector.update_rollers(self.now_ns, (float(z[0]), float(z[1])))
                if not self.events or self.events[-1][1] is not status.state:
                    self.events.append((self.seconds(), status.state))


def demo_motion(t: float) -> tuple[float, float]:
    """Accelerations up to the 2 m/s² limit, speeds up to 1 m/s, both axes, every 4 s."""
    if t < 0.0:
        return (0.0, 0.0)
    leg = int(t // 4.0) % 4
    s = t % 4.0
    ramp = min(s, 0.5) * 2.0 - max(s - 3.5, 0.0) * 2.0      # 0 → 1 m/s → 0 at 2 m/s²
    direction = [(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (-0.7071, -0.7071)][leg]
    return (ramp * direction[0], ramp * direction[1])


def random_twists(seed: int):
    """Velocity steps to random targets within 1 m/s, ramped at up to 2 m/s², every 0.8 s."""
    rng = np.random.default_rng(seed)
    targets = rng.uniform(-0.7, 0.7, (200, 2))

    def velocity(t: float) -> tuple[float, float]:
        if t < 0.0:
            return (0.0, 0.0)
        k = int(t // 0.8)
        previous = targets[k - 1] if k else np.zeros(2)
        change = targets[k] - previous
        fraction = min((t - 0.8 * k) * 2.0 / max(np.hypot(*change), 1e-9), 1.0)
        v = previous + fraction * change
        return (float(v[0]), float(v[1]))
    return velocity


@pytest.mark.parametrize('slope', [(0.0, 0.0), (math.radians(10.0), 0.6)],
                         ids=['flat', 'slope_10deg'])
@pytest.mark.parametrize('motion', ['demo', 'random'])
def test_detector_fails_to_report_slip_on_noisy_biased_data(slope, motion):
    rig = Rig(demo_motion if motion == 'demo' else random_twists(5), slope=slope)
    rig.run(60.0)
    status = rig.detector.status
    assert status.events == 0, rig.events
    assert status.state is SlipState.GRIP
    # The reading at rest is learnt, bias and slope: within 0.02 m/s² after a minute.
    assert np.allclose(status.bias, rig.bias + np.array(rig.gravity), atol=0.02)


def blocked_after(t_block: float, t_free: float):
    """Return the platform's velocity as a function of time t [s].

    0.5 m/s along x, held still from t_block to t_free.
    """
    def velocity(t: float) -> tuple[float, float]:
        return (0.0, 0.0) if t_block <= t < t_free else (0.5, 0.0)
    return velocity


def test_detector_succeeds_finding_a_blocked_platform_within_0_3_s():
    rig = Rig(blocked_after(2.0, 5.0), rollers=lambda t: (0.5, 0.0))
    rig.run(2.0)
    assert rig.detector.status.state is SlipState.GRIP
    rig.run(0.3)
    status = rig.detector.status
    assert status.slipping, rig.events
    detected = next(t for t, state in rig.events if state is SlipState.SLIPPING)
    # A roller sample may lag its stamp by up to τ = 0.15 s, so it is matched against the
    # fused velocities of the last 0.15 s, which hold the 0.5 m/s before the block until
    # 0.15 s into it; from then on every sample is outside the gate, and slip_time = 0.1 s
    # later the slip is reported: 0.25-0.27 s after the block (10 ms roller period).
    assert detected - 2.0 <= 0.3
    assert detected - 2.0 == pytest.approx(0.26, abs=0.015)
    assert status.rollers_refused
    assert status.slip_speed == pytest.approx(0.5, abs=0.05)
    variance_early = status.velocity_covariance[0, 0]
    rig.run(2.6)
    status = rig.detector.status
    assert status.slipping
    # Dead-reckoned on the IMU: the platform is still, and the estimate knows it less.
    assert abs(status.velocity[0]) < 0.05
    assert status.velocity_covariance[0, 0] > variance_early
    rig.run(0.5)     # free again at 5 s: the platform follows the rollers
    status = rig.detector.status
    assert status.state is SlipState.GRIP
    assert status.events == 1
    # The event lasted from its first sample outside the gate (0.15 s into the block) to
    # the first one inside after it (at 5 s, the rollers' 0.5 m/s matching at once).
    assert status.last_duration == pytest.approx(3.0 - 0.15, abs=0.03)


def test_detector_succeeds_finding_a_platform_sliding_while_the_rollers_hold():
    # Pushed from rest at 1 m/s² while the rollers stay at 0.
    rig = Rig(lambda t: (max(t - 1.0, 0.0) * 1.0, 0.0), rollers=lambda t: (0.0, 0.0))
    rig.run(1.0)
    rig.run(0.4)
    assert rig.detector.status.slipping, rig.events
    detected = next(t for t, state in rig.events if state is SlipState.SLIPPING)
    # Matched against the fused velocities of the last τ = 0.15 s, the rollers' 0 is
    # 1 m/s² × (t − 0.15 s) away; outside the 4σ = 0.08 m/s gate from t = 0.23 s, reported
    # slip_time = 0.1 s later: ≈ 0.33 s.
    assert detected - 1.0 == pytest.approx(0.33, abs=0.02)


def test_detector_fails_to_report_slip_from_non_finite_imu_samples():
    rig = Rig(blocked_after(1.0, 9.0), rollers=lambda t: (0.5, 0.0))
    rig.run(0.9)
    detector = rig.detector
    # From now on every IMU sample is NaN: the block at 1 s must not be reported.
    assert detector.check_imu((math.nan, 0.0, G, 0.0, 0.0, 0.0)) is ImuFault.NON_FINITE
    rig.run(1.0, imu=lambda t: (math.nan, 0.0))
    status = detector.status
    assert status.state is SlipState.NOT_MEASURED and status.events == 0
    assert detector.rejected['non_finite'] >= 200
    assert 'not finite' in status.reason


def test_detector_fails_to_report_slip_from_a_frozen_imu():
    rig = Rig(blocked_after(1.0, 9.0), rollers=lambda t: (0.5, 0.0))
    rig.run(0.9)
    frozen = rig.imu_sample()
    rig.run(1.0, imu=lambda t: frozen)
    status = rig.detector.status
    assert status.state is SlipState.NOT_MEASURED and status.events == 0
    # The first FROZEN_SAMPLES − 1 repeats are taken; every one after is refused.
    assert rig.detector.rejected['frozen'] == 200 - (FROZEN_SAMPLES - 1)
    assert 'frozen' in status.reason
    # The sensor comes back: measuring again, the velocity taken afresh from the rollers.
    # A block that began while the IMU could not be trusted is not seen then (the IMU
    # shows no change of velocity to disagree with): the price of never guessing.
    rig.run(0.5)
    assert rig.detector.status.state is SlipState.GRIP


def test_detector_fails_to_report_slip_from_a_silent_imu():
    rig = Rig(blocked_after(1.0, 9.0), rollers=lambda t: (0.5, 0.0))
    rig.run(0.9)
    rig.run(1.0, imu=lambda t: None)
    status = rig.detector.status
    assert status.state is SlipState.NOT_MEASURED and status.events == 0
    assert 'silent' in status.reason


def test_detector_fails_to_take_an_imu_stamp_going_back():
    rig = Rig(lambda t: (0.5, 0.0))
    rig.run(1.0)
    detector = rig.detector
    fault = detector.update_imu(rig.now_ns - 50_000_000, (0.0, 0.0), (0.0, 0.0))
    assert fault is ImuFault.OUT_OF_ORDER
    assert detector.status.state is SlipState.NOT_MEASURED
    assert detector.rejected['out_of_order'] == 1
    rig.run(0.1)
    assert detector.status.state is SlipState.GRIP and detector.status.events == 0


def test_detector_fails_to_report_slip_from_roller_stamps_0_15_s_late():
    # The driver stamps joint_states when it has the PDOs, on a loaded machine up to
    # 0.23 s after the drives sampled them. A sample late by up to roller_stamp_uncertainty
    # (0.15 s) matches the fused velocity of its sampling time: no slip, at the 2 m/s²
    # ramps of the demo motion (0.3 m/s of error if it were compared with now).
    rig = Rig(demo_motion, rollers=lambda t: demo_motion(t - 0.15))
    rig.run(30.0)
    assert rig.detector.status.events == 0, rig.events
