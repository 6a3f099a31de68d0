"""Physics under the emulated drives.

Two DC motors, their velocity loops, gears, the ball and the platform, stepped without CAN
(``step(dt)``), as fast as the caller likes.

Per step, for each drive: the velocity loop (or a commanded voltage) sets the terminal
voltage, the armature current advances exactly over the step
(:mod:`omniball_sim.physics.dc_motor`), and k_t × gear × (mean current) is the torque at the
roller. The rollers and the platform then move by DESIGN §3's forward dynamics
(:class:`PlatformModel`), with the rotor inertia reflected to the roller (gear² J_rotor added to
I_W), and each roller's drive train losing τ_f = b w + c σ(w) (DESIGN §3a) of the motor's torque at
the roller:

- **rolling** (the ball grips): ẇ = H⁻¹ (τ − Jᵀ F_res − τ_f), v = J w. The floor must pass
  F_f = M J ẇ + F_res through the ball; while |F_f| ≤ μ_T λ M g cos β it does.
- **slipping** (it does not): the ball spins against kinetic friction of magnitude
  μ_T λ M g cos β opposing the contact's slip velocity s = v − J w, and the platform moves
  on its own: H_s ẇ = τ − Jᵀ F_f − τ_f with H_s = H − M JᵀJ (rollers, rotors and the
  ball's spin), M v̇ = F_f − F_res. When s reverses the ball grips again: the step ends
  with the generalised momentum H_s w + M Jᵀ v conserved on the rolling manifold v = J w.
- **stuck** (rollers blocked, an injected fault): w = 0; the platform, if moving, slides on
  the blocked ball until friction stops it.
- **held by an obstacle** (:meth:`PlatformSimulator.set_obstacle`): after each step the
  obstacle's reaction takes away the platform's velocity into it; the ball, still turned
  by the rollers, then slips on the floor.

The drive-train friction is stepped implicitly (linearised backward Euler, in substeps
where it is stiff): at rest the smoothed Coulomb term is a damping c / w_s, and once
dt c / (w_s H) passes 1 a plain forward step would overshoot through w = 0 and ring.
The motors report the torque they produce, friction included, as a real drive's 0x6077.

The ball drive produces no yaw torque, so the heading stays where it starts; the pose
(x, y, yaw) in odom integrates Rot(yaw) v.
"""

from __future__ import annotations

import math
from dataclasses import replace
from enum import Enum

import numpy as np

from omniball_dynamics.platform_model import (COULOMB_SMOOTHING_SPEED, PlatformModel,
                                              PlatformParameters)
from omniball_kinematics.roller_kinematics import RollerKinematics

from omniball_sim.physics.dc_motor import DCMotor
from omniball_sim.physics.simulator_records import GroundTruth, MotorState, SimulatorConfig
from omniball_sim.physics.velocity_loop import VelocityLoop

#: |slip velocity| [m/s] below which a slipping ball is taken to grip again.
SLIP_VELOCITY_EPSILON = 1e-4


class ContactMode(Enum):
    """How the ball meets the floor."""

    ROLLING = 'rolling'
    SLIPPING = 'slipping'


class _Axis:
    """One drive + motor: what commands it and what it last did."""

    def __init__(self, config: SimulatorConfig) -> None:
        self.motor = DCMotor(config.motor)
        self.loop = VelocityLoop(config.velocity_loop, config.motor)
        self.powered = False
        self.velocity_demand = 0.0
        self.feedforward_torque = 0.0
        #: A commanded terminal voltage bypasses the velocity loop (None: drive mode).
        self.voltage_command: float | None = None
        self.voltage = 0.0
        self.mean_current = 0.0


class PlatformSimulator:
    """Two motor drives on the two rollers of one platform; ``step(dt)`` advances it."""

    def __init__(self, config: SimulatorConfig | None = None) -> None:
        self.config = config = config or SimulatorConfig()
        self.kinematics = RollerKinematics(config.roller_radius, config.roller_angle)
        self._jacobian = self.kinematics.jacobian
        self.set_platform(config.platform)
        self._axes = (_Axis(config), _Axis(config))
        self.time = 0.0
        self.roller_speeds = np.zeros(2)
        self.roller_angles = np.zeros(2)
        #: Platform velocity in base_link [m/s]; equals J w while rolling.
        self.platform_velocity = np.zeros(2)
        self.x, self.y, self.yaw = (float(v) for v in config.initial_pose)
        self.mode = ContactMode.ROLLING
        self.ball_stuck = False
        self.traction_margin = 1.0
        #: The direction (a unit vector in odom) an obstacle stops the platform moving in.
        self.obstacle: tuple[float, float] | None = None

    def set_platform(self, platform: PlatformParameters) -> None:
        """(Re)build the platform model, e.g. a new slope, keeping the motion as it is."""
        config = self.config
        reflected = config.gear_ratio ** 2 * config.motor.rotor_inertia
        self.config = replace(config, platform=platform)
        self.model = PlatformModel(self.kinematics, replace(
            platform, inertia_roller=platform.inertia_roller + reflected))
        self._mass = self.model.total_mass
        self._spin_inertia = self.model.inertia_matrix - \
            self._mass * self._jacobian.T @ self._jacobian
        self._inverse_spin_inertia = np.linalg.inv(self._spin_inertia)
        # The fastest rate [1/s] at which the drive-train friction alone changes a speed:
        # its steepest slope (at rest: b + c / w_s) over the lightest mode of each inertia.
        steepest = platform.roller_viscous_friction + \
            platform.roller_coulomb_friction / COULOMB_SMOOTHING_SPEED
        self._rolling_friction_rate = steepest / float(
            np.linalg.eigvalsh(self.model.inertia_matrix)[0])
        self._spin_friction_rate = steepest / float(np.linalg.eigvalsh(self._spin_inertia)[0])
        self._traction_coefficient = platform.traction_coefficient

    # -- inputs ---------------------------------------------------------------------------
    def set_drive_command(self, axis: int, powered: bool, velocity: float,
                          feedforward_torque: float) -> None:
        """Set what drive ``axis`` (0: roller 1, 1: roller 2) does.

        Its velocity loop tracks ``velocity`` [rad/s at the motor] with ``feedforward_torque``
        [N·m at the motor] added; unpowered, the bridge is off and the motor coasts.
        """
        state = self._axes[axis]
        state.voltage_command = None
        if not powered and state.powered:
            state.loop.reset()
        state.powered = powered
        state.velocity_demand = velocity
        state.feedforward_torque = feedforward_torque

    def set_roller_speed_targets(self, w1: float, w2: float,
                                 feedforward: tuple[float, float] = (0.0, 0.0)) -> None:
        """Both drives enabled, tracking roller speeds [rad/s] with roller torques [N·m]."""
        gear = self.config.gear_ratio
        for axis, (speed, torque) in enumerate(zip((w1, w2), feedforward)):
            self.set_drive_command(axis, True, speed * gear, torque / gear)

    def set_motor_voltage(self, axis: int, voltage: float) -> None:
        """Apply ``voltage`` [V] (clamped to the supply) to a motor, bypassing its drive loop."""
        state = self._axes[axis]
        state.voltage_command = float(voltage)
        state.powered = True
        state.loop.reset()

    def set_ball_stuck(self, stuck: bool) -> None:
        """Block the rollers (a jammed ball) or free them."""
        if stuck and not self.ball_stuck:
            self.roller_speeds = np.zeros(2)
            if float(np.hypot(*self.platform_velocity)) > SLIP_VELOCITY_EPSILON:
                self.mode = ContactMode.SLIPPING
        self.ball_stuck = stuck

    def set_obstacle(self, blocked: tuple[float, float] | None) -> None:
        """Set an obstacle that holds the platform from moving along ``blocked``.

        ``blocked`` is a unit vector in odom; the platform is held whatever the rollers do.
        None: nothing holds it.
        """
        self.obstacle = blocked

    def set_traction_coefficient(self, coefficient: float | None) -> None:
        """Override μ_T (a wet or dusty floor; 0 = no grip at all); None restores it."""
        if coefficient is None:
            coefficient = self.config.platform.traction_coefficient
        if not (math.isfinite(coefficient) and coefficient >= 0.0):
            raise ValueError(f'traction coefficient must be >= 0, got {coefficient!r}')
        self._traction_coefficient = coefficient

    @property
    def grip_limit(self) -> float:
        """μ_T λ M g cos β [N]: the most force the ball passes to the floor."""
        p = self.model.parameters
        return self._traction_coefficient * p.active_wheel_load_share * self.model.normal_force

    # -- outputs --------------------------------------------------------------------------
    def motor_state(self, axis: int) -> MotorState:
        state = self._axes[axis]
        gear = self.config.gear_ratio
        motor = state.motor.parameters
        return MotorState(angle=float(self.roller_angles[axis]) * gear,
                          velocity=float(self.roller_speeds[axis]) * gear,
                          torque=motor.torque_constant * state.mean_current,
                          current=state.motor.current, mean_current=state.mean_current,
                          voltage=state.voltage,
                          current_limited=state.loop.limited)

    def ground_truth(self) -> GroundTruth:
        return GroundTruth(time=self.time, x=self.x, y=self.y, yaw=self.yaw,
                           vx=float(self.platform_velocity[0]),
                           vy=float(self.platform_velocity[1]), yaw_rate=0.0,
                           roller_speeds=(float(self.roller_speeds[0]),
                                          float(self.roller_speeds[1])),
                           slipping=self.mode is ContactMode.SLIPPING,
                           ball_stuck=self.ball_stuck, traction_margin=self.traction_margin)

    def kinetic_energy(self) -> float:
        """Kinetic energy of rollers, rotors, ball and platform [J]."""
        w = self.roller_speeds
        v = self.platform_velocity
        return float(0.5 * w @ self._spin_inertia @ w + 0.5 * self._mass * v @ v)

    # -- stepping -------------------------------------------------------------------------
    def step(self, dt: float) -> None:
        """Advance everything by ``dt`` seconds."""
        gear = self.config.gear_ratio
        roller_torques = np.zeros(2)
        for axis, state in enumerate(self._axes):
            speed = float(self.roller_speeds[axis]) * gear
            if not state.powered:
                state.motor.open_circuit()
                state.voltage = state.mean_current = 0.0
                continue
            if state.voltage_command is not None:
                supply = state.motor.parameters.supply_voltage
                state.voltage = max(-supply, min(supply, state.voltage_command))
            else:
                state.voltage = state.loop.voltage(state.velocity_demand, speed,
                                                   state.feedforward_torque, dt)
            state.mean_current = state.motor.electrical_step(state.voltage, speed, dt)
            roller_torques[axis] = gear * state.motor.parameters.torque_constant * \
                state.mean_current
        old_speeds = self.roller_speeds
        old_velocity = self.platform_velocity
        if self.ball_stuck:
            self._step_blocked(dt)
        else:
            self._step_free(roller_torques, dt)
        if self.obstacle is not None:
            self._hold_at_obstacle()
        self.roller_angles = self.roller_angles + 0.5 * (old_speeds + self.roller_speeds) * dt
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        # Trapezoidal in position, as for the roller angles.
        vx, vy = (float(value) for value in 0.5 * (old_velocity + self.platform_velocity))
        self.x += (c * vx - s * vy) * dt
        self.y += (s * vx + c * vy) * dt
        self.time += dt

    def _accelerations(self, inertia: np.ndarray, inverse: np.ndarray, friction_rate: float,
                       generalised: np.ndarray, dt: float) -> np.ndarray:
        """Mean ẇ over the step from H ẇ = Q − τ_f(w).

        ``inverse`` = H⁻¹ serves alone when there is no friction.

        The friction is stepped linearised backward Euler, (H + h D) ẇ = Q − τ_f(w) with
        D = ∂τ_f/∂w, in substeps h short enough that h × ``friction_rate`` ≤ 1: there the
        step damps without overshooting w = 0, where a longer one (a heavy Coulomb term on
        light rollers, or a 10 ms step) could jump across it and grow. Q stays as given.

        :param inertia: H (rolling) or H_s (slipping) [kg·m²].
        :param friction_rate: the friction's steepest slope over H's smallest eigenvalue [1/s].
        :param generalised: Q, every other generalised force at the rollers [N·m].
        """
        model = self.model
        if not model.has_friction:
            return inverse @ generalised
        substeps = max(1, math.ceil(dt * friction_rate))
        h = dt / substeps
        h12, h21 = float(inertia[0, 1]), float(inertia[1, 0])
        start = self.roller_speeds
        w = start
        for _ in range(substeps):
            friction, slope = model.friction_with_slope(w)
            q1, q2 = generalised - friction
            # Cramer's rule on the 2×2 (H + h D): a tenth of np.linalg.solve's time here.
            h11 = float(inertia[0, 0] + h * slope[0])
            h22 = float(inertia[1, 1] + h * slope[1])
            determinant = h11 * h22 - h12 * h21
            w = w + h * np.array([(h22 * q1 - h12 * q2) / determinant,
                                  (h11 * q2 - h21 * q1) / determinant])
        return (w - start) / dt

    def _rolling_floor_force(self, torques: np.ndarray,
                             dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(ẇ, F_f) if the ball grips: forward dynamics and the floor force they need.

        ``model.forward_dynamics`` and ``model.traction(...).floor_force`` computing F_res
        once for both (this runs a thousand times a second per robot), the friction taken
        at the step's end (:meth:`_accelerations`); without friction exactly the model's.
        """
        model = self.model
        jacobian = self._jacobian
        resisting = model.resisting_force(jacobian @ self.roller_speeds, self.yaw)
        accelerations = self._accelerations(model.inertia_matrix, model.inverse_inertia_matrix,
                                            self._rolling_friction_rate,
                                            torques - jacobian.T @ resisting, dt)
        return accelerations, self._mass * (jacobian @ accelerations) + resisting

    def _margin(self, floor_force: np.ndarray) -> float:
        grip = self.grip_limit
        needed = float(np.hypot(*floor_force))
        if grip <= 0.0:
            return 1.0 if needed == 0.0 else -math.inf
        return 1.0 - needed / grip

    def _step_free(self, torques: np.ndarray, dt: float) -> None:
        accelerations, needed = self._rolling_floor_force(torques, dt)
        self.traction_margin = self._margin(needed)
        if self.mode is ContactMode.SLIPPING:
            # Sliding, the ball passes all the friction it can: no margin left.
            self.traction_margin = min(self.traction_margin, 0.0)
        if self.mode is ContactMode.ROLLING:
            if self.traction_margin >= 0.0:
                self.roller_speeds = self.roller_speeds + accelerations * dt
                self.platform_velocity = self._jacobian @ self.roller_speeds
                return
            self.mode = ContactMode.SLIPPING
            # The slip starts now: it will grow opposite to the force the floor passes.
            slip_direction = -needed / float(np.hypot(*needed))
        else:
            slip = self.platform_velocity - self._jacobian @ self.roller_speeds
            speed = float(np.hypot(*slip))
            slip_direction = slip / speed if speed > 0.0 else -needed / max(
                float(np.hypot(*needed)), 1e-12)
        friction = -self.grip_limit * slip_direction
        spin_accelerations = self._accelerations(self._spin_inertia, self._inverse_spin_inertia,
                                                 self._spin_friction_rate,
                                                 torques - self._jacobian.T @ friction, dt)
        resisting = self.model.resisting_force(self.platform_velocity, self.yaw)
        self.roller_speeds = self.roller_speeds + spin_accelerations * dt
        self.platform_velocity = self.platform_velocity + (friction - resisting) / self._mass * dt
        slip_after = self.platform_velocity - self._jacobian @ self.roller_speeds
        if float(slip_after @ slip_direction) <= 0.0:
            self._grip_again()

    def _grip_again(self) -> None:
        """Stick, conserving generalised momentum: the slip reversed within the step."""
        momentum = self._spin_inertia @ self.roller_speeds + \
            self._mass * self._jacobian.T @ self.platform_velocity
        self.roller_speeds = self.model.inverse_inertia_matrix @ momentum
        self.platform_velocity = self._jacobian @ self.roller_speeds
        self.mode = ContactMode.ROLLING

    def _hold_at_obstacle(self) -> None:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        bx, by = self.obstacle
        into = np.array([c * bx + s * by, -s * bx + c * by])    # Rot(yaw)ᵀ: base_link
        pressing = float(self.platform_velocity @ into)
        if pressing <= 0.0:
            return
        self.platform_velocity = self.platform_velocity - pressing * into
        slip = self.platform_velocity - self._jacobian @ self.roller_speeds
        if float(np.hypot(*slip)) > SLIP_VELOCITY_EPSILON:
            self.mode = ContactMode.SLIPPING

    def _step_blocked(self, dt: float) -> None:
        """Rollers blocked: the platform holds on the ball's grip or slides on it."""
        self.roller_speeds = np.zeros(2)
        resisting = self.model.resisting_force(self.platform_velocity, self.yaw)
        grip = self.grip_limit
        if self.mode is ContactMode.ROLLING:
            self.traction_margin = self._margin(resisting)
            if self.traction_margin >= 0.0:
                self.platform_velocity = np.zeros(2)
                return
            self.mode = ContactMode.SLIPPING
            slip_direction = -resisting / float(np.hypot(*resisting))
        else:
            speed = float(np.hypot(*self.platform_velocity))
            slip_direction = self.platform_velocity / speed if speed > 0.0 else \
                -resisting / max(float(np.hypot(*resisting)), 1e-12)
            self.traction_margin = self._margin(resisting)
        friction = -grip * slip_direction
        self.platform_velocity = self.platform_velocity + (friction - resisting) / self._mass * dt
        if float(self.platform_velocity @ slip_direction) <= SLIP_VELOCITY_EPSILON:
            self.platform_velocity = np.zeros(2)
            self.mode = ContactMode.ROLLING
