"""The drive's cascade: velocity PI loop → current setpoint → terminal voltage.

What a profile-velocity drive runs between its velocity demand and the motor bridge:

    i* = clamp(K_p e + ∫K_i e dt + τ_ff / k_t, ±I_max),     e = ω* − ω
    V  = clamp(R i* + k_e ω, ±V_supply)

The torque offset (0x60B2) enters as the feedforward current τ_ff / k_t. The current loop
is represented by its ideal law: the voltage that holds i* against the back-EMF, reached
with the armature's own time constant (the motor model integrates that lag exactly). The
integrator stops while the output saturates in the direction of the error (conditional
integration), so a blocked or current-limited motor does not wind it up.

Defaults, at the motor shaft (rad/s, A): ``kp`` = 3.5 A·s/rad and ``ki`` = 56 A/rad put the
crossover near ω_c = K_p k_t / J = 3.5 × 0.030 / 1.31e-3 ≈ 80 rad/s with the platform's
default inertia reflected to the motor (H = 0.0210 kg·m² at the roller / 4²) and the PI
zero at K_i / K_p = 16 rad/s, a fifth of it; ω_c × 1 ms = 0.08, well inside the stability
limit of a 1 ms sampled loop. ``max_current`` 15 A is the peak limit of a 24 V drive of
the EPOS4 24/5 class (5 A continuous): 3.75 × the 4 A of the 0.12 N·m rated torque, i.e.
0.45 N·m at the motor, 1.8 N·m at the roller: 86 rad/s² per roller against the default
H, enough for the 2 m/s² of ``max_linear_accel`` in every direction (one roller alone
needs 2 / R = 80 rad/s² when the motion is along its own direction).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from omniball_common.parameter_spec import ParameterSpec, defaults

from omniball_sim.physics.dc_motor import MotorParameters


#: The velocity loop as ROS parameters (sim_node, and the driver node when it embeds the
#: simulator).
VELOCITY_LOOP_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec('velocity_loop_kp', 3.5, 'proportional gain of the drives\' velocity loop',
                  'A*s/rad', 0.0, 1000.0),
    ParameterSpec('velocity_loop_ki', 56.0, 'integral gain of the drives\' velocity loop',
                  'A/rad', 0.0, 100000.0),
    ParameterSpec('max_current', 15.0, 'peak current limit of each drive', 'A', 0.1, 1000.0),
)
#: The dataclass below takes its defaults from the table.
_DEFAULTS = defaults(VELOCITY_LOOP_PARAMETERS)


@dataclass(frozen=True)
class VelocityLoopParameters:
    """Gains and limit of the drive's velocity loop (motor shaft units)."""

    kp: float = _DEFAULTS['velocity_loop_kp']
    ki: float = _DEFAULTS['velocity_loop_ki']
    max_current: float = _DEFAULTS['max_current']

    def __post_init__(self) -> None:
        for name in ('kp', 'ki', 'max_current'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'velocity loop {name} must be a finite number >= 0, '
                                 f'got {value!r}')


def velocity_loop_parameters_from(values: dict[str, object]) -> VelocityLoopParameters:
    """Read VelocityLoopParameters from a dict named as in :data:`VELOCITY_LOOP_PARAMETERS`."""
    return VelocityLoopParameters(kp=float(values['velocity_loop_kp']),
                                  ki=float(values['velocity_loop_ki']),
                                  max_current=float(values['max_current']))


class VelocityLoop:
    """One drive's velocity PI with torque feedforward and its current control law."""

    def __init__(self, parameters: VelocityLoopParameters, motor: MotorParameters) -> None:
        self.parameters = parameters
        self.motor = motor
        self.integral = 0.0
        #: The last output hit the current limit or the supply voltage.
        self.limited = False

    def reset(self) -> None:
        """Power stage off: forget the integral."""
        self.integral = 0.0
        self.limited = False

    def voltage(self, demand: float, speed: float, feedforward_torque: float,
                dt: float) -> float:
        """Terminal voltage for the next step [V] (demand and speed in rad/s at the motor)."""
        p = self.parameters
        motor = self.motor
        error = demand - speed
        unlimited = p.kp * error + self.integral + p.ki * error * dt + \
            feedforward_torque / motor.torque_constant
        current = max(-p.max_current, min(p.max_current, unlimited))
        saturated = current != unlimited
        if not saturated or (unlimited > 0.0) != (error > 0.0):
            self.integral = max(-p.max_current, min(p.max_current,
                                                    self.integral + p.ki * error * dt))
        back_emf = motor.torque_constant * speed
        wanted = motor.resistance * current + back_emf
        supply = motor.supply_voltage
        voltage = max(-supply, min(supply, wanted))
        self.limited = saturated or voltage != wanted
        return voltage
