"""Feedforward torque from the roller setpoint stream (DESIGN §3: τ = H ẇ + Jᵀ F_res).

The setpoints are the motion the drives are about to follow, so differentiating them gives
an acceleration that leads the measured motion by the drives' own lag. ẇ is the finite
difference of two successive setpoints over

- ``ramp_period``, where the drives reach each new target in a straight line over it
  (cyclic synchronous velocity, the SYNC period): that line's slope is the acceleration they
  follow while the torque of the setpoint is applied, whatever the setpoints' stamps say,
  and the speed it is computed at is the line's middle;
- else (0) their stamps, the speed that of the setpoint;

then

- low-pass filtered (first order, time constant ``time_constant``; 0 turns it off): the
  setpoint stream of cmd_vel_node mixes periodic messages with ones sent on each command,
  so two stamps can be a millisecond apart, and stamp jitter would otherwise be amplified
  into torque spikes;
- clamped so that the body acceleration |J ẇ| stays within what the floor can transmit,
  μ_T λ g cos β: a setpoint step (a restart, a source without acceleration limits) would
  otherwise command a torque that cannot move the robot faster, only spin the ball on the
  floor. The traction margin is computed from the unclamped demand, so such a step is
  reported as slipping rather than hidden.

Each setpoint also gives its hold torque h(w): τ at its own speed with ẇ = 0 (rolling
resistance, drive-train friction, slope), whatever the ramp. From the hold and line torques
of the setpoints a SYNC period passes, the driver composes the torque of the line that
period really takes, also when a late setpoint left the drive holding its target
(doc/identify.md).

Setpoints whose stamp is not after the last one, or ahead of the reader's clock, are
refused with a reason, and a stream refused for its stamps for long is taken again, as in
odometry (:class:`~omniball_dynamics.sample_checks.StampGate`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from omniball_dynamics.platform_model import PlatformModel, TractionState
from omniball_dynamics.sample_checks import NANOSECONDS, SampleRejection, StampGate


@dataclass(frozen=True)
class Feedforward:
    """One setpoint turned into torque.

    :ivar roller_speeds: w [rad/s] of the setpoint.
    :ivar roller_accelerations: ẇ [rad/s²] used for the torque (filtered, clamped).
    :ivar torque: τ at each roller [N·m].
    :ivar hold_torque: τ that holds the setpoint's speeds, ẇ = 0 [N·m]: at w itself, not at
        the line's middle, since a drive that keeps a target holds that speed.
    :ivar traction: floor force and margin of the unclamped demand.
    :ivar clamped: whether the acceleration was clamped to the grip limit.
    """

    roller_speeds: np.ndarray
    roller_accelerations: np.ndarray
    torque: np.ndarray
    hold_torque: np.ndarray
    traction: TractionState
    clamped: bool


class SetpointFeedforward:
    """Turns successive roller setpoints into feedforward torques with a platform model.

    :param model: the platform model (geometry, masses, slope).
    :param time_constant: [s] of the first-order filter on ẇ; 0 disables it.
    :param ramp_period: [s] over which the drives reach each target; 0: the stamps'.
    """

    def __init__(self, model: PlatformModel, time_constant: float,
                 ramp_period: float = 0.0) -> None:
        self.model = model
        self.time_constant = float(time_constant)
        self.ramp_period = float(ramp_period)
        self._stamps = StampGate()
        self._last_speeds: np.ndarray | None = None
        self._acceleration = np.zeros(2)

    def configure(self, model: PlatformModel, time_constant: float,
                  ramp_period: float = 0.0) -> None:
        """Take a new model, filter or ramp; the filter state and the last setpoint stay."""
        self.model = model
        self.time_constant = float(time_constant)
        self.ramp_period = float(ramp_period)

    def reset(self) -> None:
        """Forget the last setpoint and its stamp: the next one is taken as steady (ẇ = 0)."""
        self._stamps.clear()
        self._last_speeds = None
        self._acceleration = np.zeros(2)

    def update(self, stamp_ns: int, roller_speeds: tuple[float, float], heading: float,
               now_ns: int | None = None) -> Feedforward | SampleRejection:
        """Return the torque for this setpoint, or why the setpoint was refused.

        :param stamp_ns: setpoint time [ns].
        :param roller_speeds: desired (w1, w2) [rad/s].
        :param heading: platform yaw in odom [rad], which orients the slope.
        :param now_ns: the reader's clock [ns], which no stamp may lead; None offline.
        :returns: the torque, or the reason; after REANCHORED the setpoint is taken as
            steady (ẇ = 0), the start of the next derivative, and no torque comes of it.
        """
        speeds = np.asarray(roller_speeds, dtype=float)
        if not np.all(np.isfinite(speeds)):
            return SampleRejection.NON_FINITE
        last_stamp = self._stamps.last_ns
        reason = self._stamps.check(stamp_ns, now_ns)
        if reason is SampleRejection.REANCHORED:
            self._last_speeds = speeds
            self._acceleration = np.zeros(2)
        if reason is not None:
            return reason
        self._stamps.take(stamp_ns)
        ramping = self.ramp_period > 0.0
        speed_of_torque = speeds
        if last_stamp is not None and self._last_speeds is not None:
            dt = (stamp_ns - last_stamp) * NANOSECONDS
            raw = (speeds - self._last_speeds) / (self.ramp_period if ramping else dt)
            gain = dt / (self.time_constant + dt)   # backward-Euler first-order filter
            self._acceleration = self._acceleration + gain * (raw - self._acceleration)
            if ramping:
                speed_of_torque = 0.5 * (speeds + self._last_speeds)
        self._last_speeds = speeds
        demanded = self._acceleration
        used, clamped = self._clamp(demanded)
        torque = self.model.inverse_dynamics(speed_of_torque, used, heading)
        hold = self.model.inverse_dynamics(speeds, np.zeros(2), heading)
        traction = self.model.traction(speeds, demanded, heading)
        return Feedforward(speeds, used, torque, hold, traction, clamped)

    def _clamp(self, accelerations: np.ndarray) -> tuple[np.ndarray, bool]:
        """Scale ẇ (keeping its direction) so |J ẇ| ≤ μ_T λ g cos β."""
        limit = self.model.grip_limit / self.model.total_mass
        body = self.model.kinematics.body_velocity(accelerations)
        magnitude = math.hypot(float(body[0]), float(body[1]))
        if magnitude <= limit:
            return accelerations, False
        return accelerations * (limit / magnitude), True
