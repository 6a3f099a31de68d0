"""Kinematic–dynamic congruence (paper §5.2's closing claim).

For the same commands, the simulator's forward-dynamics ground truth against the kinematic
integration.

The path's velocity commands go through the same limiter as cmd_vel_node (so the drives
are asked for what the real system would ask) and the inverse kinematics; each drive's
velocity loop then tracks its roller speed with the model's feedforward torque, and the
platform moves by the forward dynamics of the Lagrange model. Two comparisons:

* ground truth against the kinematic integration of the commanded roller speeds — the
  tracking error of motors, loops and inertia (what the paper calls congruence);
* ground truth against the kinematic integration of the *simulated* roller speeds (what
  odometry computes) — zero up to rounding while the ball rolls: the dynamic model moves
  the platform exactly as Eq. 9–12 say. On a floor with too little grip for the commanded
  accelerations (``traction_coefficient``) the ball slips and the two part: the size of
  that departure is what odometry cannot see.

The feedforward may come from a model other than the plant's (``feedforward_model``): the
suite's configured model driving a plant with drive-train friction and another mass, as
dynamics_node does on a robot nobody has identified. The roller series then show what the
velocity loops must make up: the speed error and the torque the feedforward missed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from omniball_dynamics.platform_model import PlatformModel
from omniball_kinematics.command_limiter import CommandLimiter, CommandLimits
from omniball_kinematics.reference_path import Segment, command_at, duration
from omniball_sim.physics.platform_simulator import PlatformSimulator
from omniball_sim.physics.simulator_records import SimulatorConfig

#: The limits cmd_vel_node applies by default (its parameters' defaults).
DEFAULT_LIMITS = CommandLimits()
#: Simulation step [s] (the simulator's own default) and command rate [Hz].
PHYSICS_STEP = 0.001
COMMAND_RATE = 100.0
SETTLE_TIME = 1.0


@dataclass(frozen=True)
class Congruence:
    """Time series [s], [m] of one run and the distances that compare them.

    :ivar commanded: kinematic integration of the commanded roller speeds, (N, 2).
    :ivar ground_truth: the simulator's platform position, (N, 2).
    :ivar measured_kinematic: kinematic integration of the simulated roller speeds, (N, 2).

    One row of the roller series per command period, at its end (``roller_times``): the
    setpoint and the feedforward held over it, the speed reached, and the torque the motors
    delivered at the rollers (gear × k_t ī) averaged over it. The average, not a sample,
    because a setpoint step kicks the velocity loop at the period's start; over the period
    the kick is the acceleration the feedforward asked for.

    :ivar roller_times: end of each command period [s], (P,).
    :ivar roller_setpoints: commanded roller speeds [rad/s], (P, 2).
    :ivar roller_speeds: simulated roller speeds [rad/s], (P, 2).
    :ivar roller_torques: delivered torque at the rollers, period mean [N·m], (P, 2).
    :ivar feedforward: feedforward torque at the rollers [N·m], (P, 2).
    """

    times: np.ndarray
    commanded: np.ndarray
    ground_truth: np.ndarray
    measured_kinematic: np.ndarray
    roller_times: np.ndarray
    roller_setpoints: np.ndarray
    roller_speeds: np.ndarray
    roller_torques: np.ndarray
    feedforward: np.ndarray

    @property
    def tracking_error(self) -> np.ndarray:
        return np.hypot(*(self.ground_truth - self.commanded).T)

    @property
    def model_error(self) -> np.ndarray:
        return np.hypot(*(self.ground_truth - self.measured_kinematic).T)

    @property
    def speed_error_rms(self) -> float:
        """RMS over both rollers of setpoint − simulated speed [rad/s]."""
        return float(np.sqrt(np.mean((self.roller_setpoints - self.roller_speeds) ** 2)))

    @property
    def torque_error_rms(self) -> float:
        """RMS over both rollers of delivered − feedforward torque [N·m].

        What the feedforward failed to predict, left to the velocity loops.
        """
        return float(np.sqrt(np.mean((self.roller_torques - self.feedforward) ** 2)))

    def torque_error_between(self, start: float, end: float) -> np.ndarray:
        """Mean delivered − feedforward torque per roller [N·m] over [start, end) [s]."""
        inside = (self.roller_times >= start) & (self.roller_times < end)
        return (self.roller_torques[inside] - self.feedforward[inside]).mean(axis=0)


def run_congruence(segments: tuple[Segment, ...], config: SimulatorConfig | None = None,
                   limits: CommandLimits = DEFAULT_LIMITS,
                   traction_coefficient: float | None = None,
                   feedforward_model: PlatformModel | None = None) -> Congruence:
    """Drive ``segments`` in the simulator and integrate the kinematics beside it.

    :param traction_coefficient: μ_T of the floor for this run (None: the configured one).
    :param feedforward_model: the model of the feedforward torque (None: the plant's own,
        rotor inertia and friction included: a perfect feedforward).
    """
    simulator = PlatformSimulator(config)
    simulator.set_traction_coefficient(traction_coefficient)
    kinematics = simulator.kinematics
    model = feedforward_model or simulator.model
    gear = simulator.config.gear_ratio
    limiter = CommandLimiter(kinematics, limits)
    steps_per_command = round(1.0 / (COMMAND_RATE * PHYSICS_STEP))
    total_steps = round((duration(segments) + SETTLE_TIME) / PHYSICS_STEP)

    times, commanded, truth, measured = [], [], [], []
    roller_times, setpoints, speeds, torques, feedforwards = [], [], [], [], []
    delivered = np.zeros(2)
    command_xy = np.zeros(2)
    measured_xy = np.zeros(2)
    w_command = np.zeros(2)
    previous_command = np.zeros(2)
    for step in range(total_steps):
        t = step * PHYSICS_STEP
        if step % steps_per_command == 0:
            target = command_at(segments, t)
            limited = limiter.step(target[0], target[1], 1.0 / COMMAND_RATE)
            previous_command = w_command
            w_command = np.array([limited.w1, limited.w2])
            acceleration = (w_command - previous_command) * COMMAND_RATE
            feedforward = model.inverse_dynamics(w_command, acceleration)
            simulator.set_roller_speed_targets(w_command[0], w_command[1],
                                               (float(feedforward[0]), float(feedforward[1])))
        before = simulator.roller_speeds.copy()
        simulator.step(PHYSICS_STEP)
        delivered = delivered + [gear * simulator.motor_state(axis).torque for axis in (0, 1)]
        # Trapezoid on the simulated roller speeds; rectangle on the piecewise-constant
        # commands (heading stays 0, so body and odom axes coincide).
        measured_xy = measured_xy + kinematics.body_velocity(
            0.5 * (before + simulator.roller_speeds)) * PHYSICS_STEP
        command_xy = command_xy + kinematics.body_velocity(w_command) * PHYSICS_STEP
        if step % steps_per_command == 0:
            times.append(t + PHYSICS_STEP)
            commanded.append(command_xy)
            truth.append((simulator.x, simulator.y))
            measured.append(measured_xy)
        if (step + 1) % steps_per_command == 0:
            roller_times.append(t + PHYSICS_STEP)
            setpoints.append(w_command)
            speeds.append(simulator.roller_speeds.copy())
            torques.append(delivered / steps_per_command)
            feedforwards.append(feedforward)
            delivered = np.zeros(2)
    return Congruence(np.array(times), np.array(commanded), np.array(truth),
                      np.array(measured), np.array(roller_times), np.array(setpoints),
                      np.array(speeds), np.array(torques), np.array(feedforwards))
