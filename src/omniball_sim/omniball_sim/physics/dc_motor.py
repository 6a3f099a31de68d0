"""Permanent-magnet DC motor: armature circuit and rotor (one per roller drive).

    L di/dt = V − R i − k_e ω          (armature)
    J dω/dt = k_t i − τ_load            (rotor, k_t = k_e in SI units)

The electrical time constant L/R (a few tenths of a millisecond) is far below the 1 ms
step of the simulation, so explicit Euler on the current would diverge. Over one step the
speed is held and the current equation, linear with constant coefficients, is solved
exactly:

    i(t+h) = i_ss + (i(t) − i_ss) e^(−h/τ_e),     i_ss = (V − k_e ω) / R,   τ_e = L / R

and the mechanics use the mean current over the step,
``ī = i_ss + (i(t) − i_ss) (τ_e / h) (1 − e^(−h/τ_e))``, so the torque and the energy
drawn are those of the exact exponential. The result is unconditionally stable in the
electrical mode; the mechanical mode (τ_m = R J / k²) is integrated explicitly and needs
h < 2 τ_m, which the bare rotor (τ_m ≈ 4.7 ms) and a fortiori the loaded drive meet.

Default constants are those of a 24 V, ~100 W graphite-brush motor of the maxon RE 40
class, chosen so that with the 4:1 gear the roller reaches 150 rad/s (600 rad/s at the
motor) with a quarter of the supply left for current control:

- ``torque_constant`` 0.030 N·m/A (= back-EMF constant, V·s/rad): no-load speed at 24 V
  is 24 / 0.030 = 800 rad/s (7640 rpm) → 200 rad/s at the roller;
- ``resistance`` 0.30 Ω: stall current 80 A at 24 V (the drive limits it, see
  :mod:`omniball_sim.physics.velocity_loop`);
- ``inductance`` 0.08 mH: τ_e = 0.27 ms;
- ``rotor_inertia`` 1.4e-5 kg·m² (140 g·cm²): τ_m = 4.7 ms unloaded; 16 × 1.4e-5 =
  2.24e-4 kg·m² reflected to the roller through the 4:1 gear;
- rated torque 0.12 N·m (the driver's ``rated_torque``, 0x6076) is 4 A continuous.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from omniball_common.parameter_spec import ParameterSpec, defaults


#: The motor as ROS parameters (sim_node, and the driver node when it embeds the simulator).
MOTOR_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec('motor_resistance', 0.30, 'armature (terminal) resistance R_a', 'ohm',
                  1e-3, 100.0),
    ParameterSpec('motor_inductance', 0.08e-3, 'armature inductance L', 'H', 1e-6, 1.0),
    ParameterSpec('motor_torque_constant', 0.030,
                  'torque constant k_t = back-EMF constant k_e', 'N*m/A', 1e-4, 10.0),
    ParameterSpec('motor_rotor_inertia', 1.4e-5, 'rotor inertia at the motor shaft', 'kg*m^2',
                  1e-8, 1.0),
    ParameterSpec('supply_voltage', 24.0, 'DC supply of the drives', 'V', 1.0, 1000.0),
)
#: The dataclass below takes its defaults from the table.
_DEFAULTS = defaults(MOTOR_PARAMETERS)


@dataclass(frozen=True)
class MotorParameters:
    """Electrical and mechanical constants of one motor (SI units, at the motor shaft)."""

    resistance: float = _DEFAULTS['motor_resistance']
    inductance: float = _DEFAULTS['motor_inductance']
    torque_constant: float = _DEFAULTS['motor_torque_constant']
    rotor_inertia: float = _DEFAULTS['motor_rotor_inertia']
    supply_voltage: float = _DEFAULTS['supply_voltage']

    def __post_init__(self) -> None:
        for name in ('resistance', 'inductance', 'torque_constant', 'rotor_inertia',
                     'supply_voltage'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'motor {name} must be a positive finite number, got {value!r}')

    @property
    def electrical_time_constant(self) -> float:
        """τ_e = L / R [s]."""
        return self.inductance / self.resistance

    @property
    def mechanical_time_constant(self) -> float:
        """τ_m = R J / (k_t k_e) [s] of the bare rotor."""
        return self.resistance * self.rotor_inertia / self.torque_constant ** 2

    @property
    def no_load_speed(self) -> float:
        """V / k_e [rad/s] at the supply voltage, without friction."""
        return self.supply_voltage / self.torque_constant

    @property
    def stall_current(self) -> float:
        """V / R [A] at the supply voltage."""
        return self.supply_voltage / self.resistance


def motor_parameters_from(values: dict[str, object]) -> MotorParameters:
    """Return MotorParameters from a parameter dictionary named as in :data:`MOTOR_PARAMETERS`."""
    return MotorParameters(resistance=float(values['motor_resistance']),
                           inductance=float(values['motor_inductance']),
                           torque_constant=float(values['motor_torque_constant']),
                           rotor_inertia=float(values['motor_rotor_inertia']),
                           supply_voltage=float(values['supply_voltage']))


class DCMotor:
    """Armature state of one motor; the rotor speed is owned by whoever couples it.

    :meth:`electrical_step` is the coupled use (the platform integrates the rotor with
    everything it drives); :meth:`step` integrates this rotor alone under a load torque.
    """

    def __init__(self, parameters: MotorParameters | None = None) -> None:
        self.parameters = parameters or MotorParameters()
        self.current = 0.0
        #: Rotor speed [rad/s] and angle [rad], used by :meth:`step` only.
        self.speed = 0.0
        self.angle = 0.0

    def electrical_step(self, voltage: float, speed: float, dt: float) -> float:
        """Advance the current by ``dt`` at terminal ``voltage`` and rotor ``speed``.

        :returns: the mean current over the step [A] (torque = k_t × it).
        """
        p = self.parameters
        tau = p.electrical_time_constant
        steady = (voltage - p.torque_constant * speed) / p.resistance
        decay = math.exp(-dt / tau)
        start = self.current
        self.current = steady + (start - steady) * decay
        return steady + (start - steady) * tau / dt * (1.0 - decay)

    def open_circuit(self) -> None:
        """Bridge off: no current flows (the freewheel transient is far below a step)."""
        self.current = 0.0

    def step(self, voltage: float, load_torque: float, dt: float) -> float:
        """Step the bare motor: current, then rotor speed and angle, under ``load_torque``.

        :returns: the mean current over the step [A].
        """
        p = self.parameters
        current = self.electrical_step(voltage, self.speed, dt)
        old_speed = self.speed
        self.speed += (p.torque_constant * current - load_torque) / p.rotor_inertia * dt
        self.angle += 0.5 * (old_speed + self.speed) * dt
        return current
