"""Slip of the ball, measured: the rollers' velocity against the IMU's accelerations (DESIGN §3b).

The traction margin predicts slip from the demanded force; this measures it, and reports
what it finds as :mod:`omniball_dynamics.slip_status` defines it.

Model: a linear Kalman filter in base_link, stepped at every IMU sample and corrected by
every roller sample.

- State x = (v_x, v_y, b_x, b_y): the platform's velocity [m/s] and what the IMU reads in
  the plane at rest [m/s²]: the accelerometer's bias plus the slope's share of gravity,
  g sin β u (:func:`omniball_dynamics.imu_frame.planar_gravity`). One state for both: the
  ball drive cannot turn the platform, so gravity stays put in base_link, whereas a heading
  integrated from a gyro drifts with its bias (±0.5 °/s uncalibrated, on a 10° slope
  0.015 m/s² more error each second if gravity were turned with it). Covariance P.
- Process, over Δt from one IMU sample to the next: v ← v + (f − b) Δt, b ← b, with
  f the in-plane specific force at base_link's origin (the IMU's reading turned into
  base_link, lever arm taken off: :func:`omniball_dynamics.imu_frame.base_specific_force`).
  Its noise: Var w_v = σ_f² Δt² per
  axis, σ_f² the accelerometer's white-noise variance per sample (as the message reports
  it, else N²/Δt from the noise density N), and Var w_b = q_b² Δt (the bias random walk).
  So F = [[I, −Δt I], [0, I]] and P ← F P Fᵀ + Q.
- Measurement, at each roller sample: z = J w = v(t − ℓ) + n, Var n = σ_r² I, with σ_r
  (``roller_velocity_noise``) what the rollers' velocity and the platform's differ by
  while gripping, and ℓ ∈ [0, τ] (``roller_stamp_uncertainty``) the unknown lag of the
  stamp behind the sampling: the driver stamps joint_states when it has the drives' PDOs,
  which a loaded machine delays. z is compared with the filter's velocity at the IMU
  samples of the last τ (the current one brought to the roller stamp with the last
  acceleration) and the closest is taken: a late sample matches the velocity of its
  sampling time, a slip matches none. The innovation so found corrects the current state
  (the IMU carries the velocity from then to now).
- Start: v = the first roller velocity (variance σ_r²), b = g sin β u from the slope
  parameters and the heading then, with the bias bound squared (``imu_accel_bias``) per
  axis. A later restart (after bad IMU input) keeps b and its variance.

Slip is a disagreement beyond the noise: the innovation y = z − v, S = P_vv + Var n, and
d = √(yᵀ S⁻¹ y) in σ. While gripping, a sample with d above ``slip_gate`` is not applied
(an outlier must not drag the estimate); once d has stayed above the gate for ``slip_time``
the ball slips, from the first such sample on. While slipping no roller sample is applied:
the velocity dead-reckons on the IMU and P_vv grows at the rate its noise and the bias's
uncertainty give. Grip returns once d has stayed within the gate for ``slip_time``. Either
way counts: the ball spinning while the platform stays back, the platform sliding while the
rollers hold.

Bad IMU input never reports slip: a sample that is not finite, or the same values
:data:`FROZEN_SAMPLES` times in a row (a frozen sensor; the IMU's noise makes an exact
repeat of all six axes all but impossible), is refused and leaves the detector unable to
measure, as does an IMU silent for :data:`IMU_SILENT_AFTER`. The next good sample starts it
afresh: the velocity from the next roller sample, the bias estimate kept.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np

from omniball_common.parameter_spec import ParameterSpec

from omniball_dynamics.imu_frame import IMU_ACCEL_PARAMETERS
from omniball_dynamics.sample_checks import NANOSECONDS
from omniball_dynamics.slip_status import ImuFault, SlipState, SlipStatus

#: The same IMU values this many samples in a row are a frozen sensor. An ICM-42688-P at
#: 200 Hz has a noise of about 2 LSB (±16 g) on each accelerometer axis and 0.7 LSB
#: (±2000 °/s) on each gyro axis: two successive samples agree on all six axes with a
#: chance near 2e-4, five in a row near 1e-15.
FROZEN_SAMPLES = 5
#: An IMU silent for this long [s] leaves the detector unable to measure, as it leaves the
#: heading held (IMU_TIMEOUT of dynamics_node's imu intake). A shorter gap (a late sample:
#: a busy executor, an IMU driver reading its FIFO in a burst) is integrated with the sample's
#: acceleration: exact for an IMU that reports the mean over its period, as the simulated
#: one does over the time since its last sample. Starting afresh after a gap would take the
#: rollers' velocity as the truth, and lose a slip under way.
IMU_SILENT_AFTER = 0.5
#: A roller sample further than this [s] from the filter's time is not compared: the
#: alignment by the last acceleration would be a guess (at the 2 m/s² limit, 0.05 s of it
#: is already 0.1 m/s, five times the rollers' noise).
MAX_ALIGNMENT = 0.05

SLIP_GATE = ParameterSpec(
    'slip_gate', 4.0,
    'the rollers\' velocity and the IMU-fused one disagree by more than this, in standard '
    'deviations of their difference, for slip_time: the ball slips', 'sigma', 1.0, 100.0,
    runtime=True)
SLIP_TIME = ParameterSpec(
    'slip_time', 0.1, 'how long the disagreement must last before slip is reported (and '
    'the agreement before grip is)', 's', 0.01, 5.0, runtime=True)
ROLLER_STAMP_UNCERTAINTY = ParameterSpec(
    'roller_stamp_uncertainty', 0.15,
    'how long a joint_states stamp may lag the sampling of its velocities: a roller sample '
    'is compared with the fused velocity of that long before it too', 's', 0.0, 1.0,
    runtime=True)
ROLLER_VELOCITY_NOISE = ParameterSpec(
    'roller_velocity_noise', 0.02,
    'standard deviation of the rollers\' velocity J w as a measurement of the platform\'s '
    'while the ball grips', 'm/s', 1e-4, 1.0, runtime=True)
#: What dynamics_node declares for the detector; the accelerometer's errors are the IMU's.
SLIP_DETECTOR_PARAMETERS: tuple[ParameterSpec, ...] = (
    (SLIP_GATE, SLIP_TIME, ROLLER_VELOCITY_NOISE, ROLLER_STAMP_UNCERTAINTY) +
    IMU_ACCEL_PARAMETERS)


@dataclass(frozen=True)
class SlipConfig:
    """The detector's parameters (see the specs)."""

    gate: float = SLIP_GATE.default
    time: float = SLIP_TIME.default
    roller_velocity_noise: float = ROLLER_VELOCITY_NOISE.default
    roller_stamp_uncertainty: float = ROLLER_STAMP_UNCERTAINTY.default
    accel_noise_density: float = IMU_ACCEL_PARAMETERS[0].default
    accel_bias: float = IMU_ACCEL_PARAMETERS[1].default
    accel_bias_random_walk: float = IMU_ACCEL_PARAMETERS[2].default

    @classmethod
    def from_values(cls, values: dict[str, object]) -> SlipConfig:
        return cls(*(float(values[spec.name]) for spec in SLIP_DETECTOR_PARAMETERS))


@dataclass
class _Events:
    """The slip events so far and the sample times the gate's timers started at [ns]."""

    count: int = 0
    finished_duration: float = 0.0
    last_duration: float = 0.0
    started_ns: int | None = None
    outside_since_ns: int | None = None
    inside_since_ns: int | None = None
    latest_ns: int = 0

    def current(self) -> float:
        if self.started_ns is None:
            return 0.0
        return (self.latest_ns - self.started_ns) * NANOSECONDS


@dataclass
class _ImuHistory:
    """What the frozen-sensor check remembers."""

    values: tuple[float, ...] | None = None
    repeats: int = 0


class SlipDetector:
    """Velocity and accelerometer bias from IMU and rollers; slip from their disagreement.

    :param config: gate, time and noise model.
    """

    def __init__(self, config: SlipConfig = SlipConfig()) -> None:
        self.config = config
        self.rejected: dict[str, int] = {fault.value: 0 for fault in ImuFault}
        self._history = _ImuHistory()
        self._events = _Events()
        self._x = np.zeros(4)
        self._p = np.diag([0.0, 0.0, config.accel_bias ** 2, config.accel_bias ** 2])
        self._imu_ns: int | None = None
        self._acceleration = np.zeros(2)
        self._initialised = False
        self._reason = 'no imu sample yet'
        self._slip_speed = 0.0
        self._innovation = 0.0
        self._outside = False
        #: The filter's velocity at the IMU samples of the last roller_stamp_uncertainty.
        self._velocities: collections.deque[tuple[int, np.ndarray]] = collections.deque()
        #: b has been started from the slope's gravity (it is kept from then on).
        self._started = False

    def configure(self, config: SlipConfig) -> None:
        """Take a new gate, time or noise model; the estimate is kept."""
        self.config = config

    # -- IMU -----------------------------------------------------------------------------
    def check_imu(self, values: tuple[float, ...]) -> ImuFault | None:
        """Refuse a non-finite sample, or a frozen sensor's, before anything uses it.

        :param values: every number the sample carries (specific force and angular
            velocity): a frozen sensor repeats all of them exactly.
        :returns: why it is refused (counted, and the detector cannot measure), or None.
        """
        history = self._history
        if not all(math.isfinite(v) for v in values):
            return self._refuse(ImuFault.NON_FINITE, 'imu sample not finite')
        if values == history.values:
            history.repeats += 1
        else:
            history.values, history.repeats = values, 1
        if history.repeats >= FROZEN_SAMPLES:
            return self._refuse(ImuFault.FROZEN, f'imu frozen: the same values '
                                f'{history.repeats} times in a row')
        return None

    def _refuse(self, fault: ImuFault, reason: str) -> ImuFault:
        self.rejected[fault.value] += 1
        self.cannot_measure(reason)
        return fault

    def cannot_measure(self, reason: str) -> None:
        """Mark the IMU as not to be trusted (bad, silent, switched off).

        No slip is reported until a good sample and a roller sample start the filter again.
        """
        if self._events.started_ns is not None:
            self._end_event(self._events.latest_ns)
        self._initialised = self._outside = False
        self._imu_ns = None
        self._reason = reason
        self._slip_speed = 0.0
        self._events.outside_since_ns = self._events.inside_since_ns = None

    def update_imu(self, stamp_ns: int, force: tuple[float, float],
                   gravity: tuple[float, float] = (0.0, 0.0),
                   force_variance: float | None = None) -> ImuFault | None:
        """Step the filter to one IMU sample that passed :meth:`check_imu`.

        :param force: in-plane specific force at base_link's origin [m/s²].
        :param gravity: what the slope adds to it [m/s²] (planar_gravity): the start of b.
        :param force_variance: its white-noise variance per sample [(m/s²)²]; None or ≤ 0:
            from the noise density.
        :returns: OUT_OF_ORDER (refused, counted, the detector cannot measure) for a stamp
            not after the last one, else None.
        """
        acceleration = np.array(force, dtype=float)
        if not self._started:
            self._x[2:] = gravity
        if self._imu_ns is not None and stamp_ns <= self._imu_ns:
            return self._refuse(ImuFault.OUT_OF_ORDER, 'imu stamp not after the last one')
        if self._imu_ns is None:
            self._start_imu(stamp_ns, acceleration)
            return None
        dt = (stamp_ns - self._imu_ns) * NANOSECONDS
        if dt > IMU_SILENT_AFTER:
            self.cannot_measure(f'imu silent for {dt:.3f} s')
            self._imu_ns, self._acceleration = stamp_ns, acceleration
            return None
        self._imu_ns = stamp_ns
        self._acceleration = acceleration
        if not self._initialised:
            return None
        if force_variance is None or force_variance <= 0.0:
            force_variance = self.config.accel_noise_density ** 2 / dt
        transition = np.eye(4)
        transition[0, 2] = transition[1, 3] = -dt
        self._x = transition @ self._x
        self._x[:2] += acceleration * dt
        self._velocities.append((stamp_ns, self._x[:2].copy()))
        while self._velocities[0][0] < stamp_ns - round(
                (self.config.roller_stamp_uncertainty + MAX_ALIGNMENT) / NANOSECONDS):
            self._velocities.popleft()
        noise = np.diag([force_variance * dt * dt] * 2 +
                        [self.config.accel_bias_random_walk ** 2 * dt] * 2)
        self._p = transition @ self._p @ transition.T + noise
        return None

    def _start_imu(self, stamp_ns: int, acceleration: np.ndarray) -> None:
        self._imu_ns = stamp_ns
        self._acceleration = acceleration
        if not self._initialised:
            self._reason = 'waiting for a roller sample'

    # -- rollers -------------------------------------------------------------------------
    def update_rollers(self, stamp_ns: int, velocity: tuple[float, float]) -> SlipStatus:
        """Compare one roller velocity J w [m/s, base_link] with the filter's."""
        z = np.array(velocity, dtype=float)
        events = self._events
        if self._imu_ns is None:
            return self.status
        skew = (self._imu_ns - stamp_ns) * NANOSECONDS
        if skew < -IMU_SILENT_AFTER:
            self.cannot_measure(f'imu silent for {-skew:.3f} s')
            return self.status
        if abs(skew) > MAX_ALIGNMENT:
            # The IMU is late (or the rollers are): this sample is not compared.
            return self.status
        r = self.config.roller_velocity_noise ** 2
        # The current estimate at the roller stamp, by the last acceleration.
        now = self._x[:2] - (self._acceleration - self._x[2:]) * skew
        if not self._initialised:
            self._x[:2] = z + (self._acceleration - self._x[2:]) * skew
            self._p[:2, :] = 0.0
            self._p[:, :2] = 0.0
            self._p[0, 0] = self._p[1, 1] = r
            self._initialised = self._started = True
            self._reason = ''
            return self.status
        events.latest_ns = stamp_ns
        innovation = min((z - v for v in self._velocities_since(stamp_ns)),
                         key=lambda y: float(y @ y), default=z - now)
        if float((z - now) @ (z - now)) <= float(innovation @ innovation):
            innovation = z - now
        s = self._p[:2, :2] + r * np.eye(2)
        d = math.sqrt(max(float(innovation @ np.linalg.solve(s, innovation)), 0.0))
        self._innovation = d
        self._slip_speed = float(np.hypot(*innovation))
        outside = self._outside = d > self.config.gate
        slip_ns = round(self.config.time / NANOSECONDS)
        if events.started_ns is None:
            if outside:
                if events.outside_since_ns is None:
                    events.outside_since_ns = stamp_ns
                if stamp_ns - events.outside_since_ns >= slip_ns:
                    events.count += 1
                    events.started_ns = events.outside_since_ns
                    events.inside_since_ns = None
            else:
                events.outside_since_ns = None
                self._correct(innovation, s, r)
        elif outside:
            events.inside_since_ns = None
        else:
            if events.inside_since_ns is None:
                events.inside_since_ns = stamp_ns
            self._correct(innovation, s, r)
            if stamp_ns - events.inside_since_ns >= slip_ns:
                self._end_event(events.inside_since_ns)
        return self.status

    def _velocities_since(self, stamp_ns: int) -> list[np.ndarray]:
        """Return the filter's velocities at the IMU samples shortly before ``stamp_ns``.

        Those within roller_stamp_uncertainty before ``stamp_ns`` (none after it).
        """
        start = stamp_ns - round(self.config.roller_stamp_uncertainty / NANOSECONDS)
        return [v for when, v in self._velocities if start <= when <= stamp_ns]

    def _correct(self, innovation: np.ndarray, s: np.ndarray, r: float) -> None:
        gain = self._p[:, :2] @ np.linalg.inv(s)
        self._x = self._x + gain @ innovation
        # Joseph form: P stays symmetric and positive definite over many updates.
        keep = np.eye(4)
        keep[:, :2] -= gain
        self._p = keep @ self._p @ keep.T + r * gain @ gain.T

    def _end_event(self, end_ns: int) -> None:
        events = self._events
        assert events.started_ns is not None
        duration = max(end_ns - events.started_ns, 0) * NANOSECONDS
        events.finished_duration += duration
        events.last_duration = duration
        events.started_ns = None
        events.outside_since_ns = None

    # -- output --------------------------------------------------------------------------
    @property
    def status(self) -> SlipStatus:
        events = self._events
        if not self._initialised:
            state = SlipState.NOT_MEASURED
        elif events.started_ns is not None:
            state = SlipState.SLIPPING
        else:
            state = SlipState.GRIP
        return SlipStatus(state, self._reason, (float(self._x[0]), float(self._x[1])),
                          self._p[:2, :2].copy(), (float(self._x[2]), float(self._x[3])),
                          self._slip_speed if self._initialised else 0.0, self._innovation,
                          events.count, events.finished_duration + events.current(),
                          events.last_duration,
                          self._initialised and (self._outside or state is SlipState.SLIPPING))
