"""Lagrange model of the platform in roller coordinates (paper §4.3 and §5.2, DESIGN §3).

Generalised coordinates are the two roller angles; the rolling constraint v = J w (no slip
at the rollers, none at the floor) eliminates the platform velocity, so

    K = ½ M_eff |J w|² + ½ I_W |w|²   ⇒   H = M_eff JᵀJ + I_W I₂,   M_eff = M + I_M / r²

because the ball rolls on the floor at |v| / r. The paper's Eq. 22 instead attaches I_M to
the yaw rate, which this drive cannot produce, so its I_M drops out (M_eff = M); that form
is kept selectable (``inertia_form='paper_eq22'``) for comparison.

External generalised forces enter through the resisting force the drive must supply, and
each roller's drive train loses a friction torque of its own (DESIGN §3a)::

    F_res = M g sin β · u + C_rr M g cos β · v̂          (base_link, N)
    τ_f   = b w + c σ(w)                                 (per roller, N·m)
    τ     = H ẇ + Jᵀ F_res + τ_f                         (inverse dynamics, N·m per roller)
    ẇ     = H⁻¹ (τ − Jᵀ F_res − τ_f)                     (forward dynamics)

with u the uphill unit vector in base_link, b and c the viscous and Coulomb friction of a
roller and its drive train at the roller, and σ the sign of w made smooth through rest
(:func:`smooth_sign`). The floor must pass F_f = M a + F_res through the ball, which grips
up to μ_T λ M g cos β; τ_f is lost inside the drive train and never reaches the floor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from omniball_common.parameter_spec import BALL_RADIUS, ParameterSpec, defaults
from omniball_kinematics.roller_kinematics import RollerKinematics

GRAVITY = 9.80665
#: Below this speed [m/s] the rolling-resistance direction fades out linearly, so the
#: force is continuous through rest instead of flipping sign at every zero crossing.
ROLLING_RESISTANCE_SPEED_EPSILON = 1e-3
#: Roller speed w_s [rad/s] over which the Coulomb friction's sign turns: σ = tanh(w / w_s).
#: A true sign would flip the feedforward by 2c at every setpoint through zero and make the
#: plant's equations discontinuous, so a fixed step would chatter about w = 0. 0.5 rad/s is
#: R w_s = 12.5 mm/s at a roller's rim: at the 2 m/s² acceleration limit (57 rad/s² at a
#: roller) σ goes from −0.76 to 0.76 in about two 100 Hz control periods instead of one
#: jump; one encoder increment per period at rest (0.04 rad/s) moves σ by under 0.08; and
#: from 2.5 rad/s on σ is within 0.01 % of ±1. The price: at rest σ is a damping c / w_s,
#: so a torque below c creeps instead of sticking, at under w_s atanh(τ / c).
COULOMB_SMOOTHING_SPEED = 0.5
INERTIA_FORMS = ('rolling', 'paper_eq22')
#: Table 1 gives 15 kg for the robot; §5.2 computes with 10.1 + 0.5 + 0.4 = 11 kg.
TABLE1_TOTAL_MASS = 15.0

#: Parameters of the model as every node and the simulator declare them (DESIGN §1).
PLATFORM_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec('mass_platform', 10.1, 'platform mass M_p (14.1 gives the 15 kg of Table 1)',
                  'kg', 0.1, 1000.0),
    ParameterSpec('mass_active_wheel', 0.5, 'mass of the active spherical wheel M_RA', 'kg',
                  0.0, 100.0),
    ParameterSpec('mass_passive_wheels', 0.4, 'mass of the four passive casters M_RP', 'kg',
                  0.0, 100.0),
    ParameterSpec('inertia_robot', 0.6895, 'yaw inertia I_R of the robot (paper Eq. 22 form only)',
                  'kg*m^2', 0.0, 1000.0),
    ParameterSpec('inertia_ball', 0.0125, 'inertia I_M of the active ball', 'kg*m^2', 0.0, 10.0),
    ParameterSpec('inertia_roller', 0.0125, 'inertia I_W of each roller and its drive train, '
                  'at the roller', 'kg*m^2', 1e-6, 10.0),
    # The floor under the robot may change while it runs; the robot itself does not.
    ParameterSpec('slope_angle', 0.0, 'floor inclination β', 'rad', -math.pi / 3, math.pi / 3,
                  runtime=True),
    ParameterSpec('slope_direction', 0.0, 'uphill heading of the slope in the odom frame',
                  'rad', -2 * math.pi, 2 * math.pi, runtime=True),
    ParameterSpec('rolling_resistance', 0.02, 'rolling-resistance coefficient C_rr', '', 0.0, 1.0,
                  runtime=True),
    ParameterSpec('traction_coefficient', 0.8, 'ball-floor friction coefficient μ_T', '',
                  0.01, 3.0, runtime=True),
    ParameterSpec('active_wheel_load_share', 0.5,
                  'share λ of the normal load carried by the active ball', '', 0.01, 1.0),
    ParameterSpec('roller_viscous_friction', 0.0, 'viscous friction b of each roller and its '
                  'drive train, at the roller: b w of its torque is lost', 'N*m*s/rad', 0.0, 1.0),
    ParameterSpec('roller_coulomb_friction', 0.0, 'Coulomb friction c of each roller and its '
                  'drive train, at the roller: c tanh(w / w_s) of its torque is lost, w_s = '
                  f'{COULOMB_SMOOTHING_SPEED} rad/s',
                  'N*m', 0.0, 10.0),
    ParameterSpec('inertia_form', 'rolling',
                  'rolling: ball inertia as it rolls (M + I_M/r²); paper_eq22: as printed', '',
                  choices=INERTIA_FORMS),
)
#: The dataclass below takes its defaults from the table.
_DEFAULTS = defaults(PLATFORM_PARAMETERS)


@dataclass(frozen=True)
class PlatformParameters:
    """Physical parameters.

    The defaults, those of :data:`PLATFORM_PARAMETERS`, reproduce the paper's §5.2 values.

    The paper leaves C_rr, μ_T, λ and the slope unstated; the defaults here are assumptions:
    C_rr = 0.02 (rubber on concrete), μ_T = 0.8 (dry rubber on concrete), λ = 0.5 (the
    shock absorber presses the ball with half the weight; the casters carry the rest).
    The paper's model has no drive-train friction: b = c = 0 by default.
    The inertias are the paper's placeholders (0.0125 kg·m² fits no 0.5 kg ball of this size).
    """

    mass_platform: float = _DEFAULTS['mass_platform']
    mass_active_wheel: float = _DEFAULTS['mass_active_wheel']
    mass_passive_wheels: float = _DEFAULTS['mass_passive_wheels']
    inertia_robot: float = _DEFAULTS['inertia_robot']
    inertia_ball: float = _DEFAULTS['inertia_ball']
    inertia_roller: float = _DEFAULTS['inertia_roller']
    ball_radius: float = BALL_RADIUS.default
    slope_angle: float = _DEFAULTS['slope_angle']
    slope_direction: float = _DEFAULTS['slope_direction']
    rolling_resistance: float = _DEFAULTS['rolling_resistance']
    traction_coefficient: float = _DEFAULTS['traction_coefficient']
    active_wheel_load_share: float = _DEFAULTS['active_wheel_load_share']
    roller_viscous_friction: float = _DEFAULTS['roller_viscous_friction']
    roller_coulomb_friction: float = _DEFAULTS['roller_coulomb_friction']
    inertia_form: str = _DEFAULTS['inertia_form']

    @property
    def total_mass(self) -> float:
        """M = M_p + M_RA + M_RP."""
        return self.mass_platform + self.mass_active_wheel + self.mass_passive_wheels

    @classmethod
    def table1(cls, **overrides: float) -> PlatformParameters:
        """Return the 15 kg robot of Table 1: the difference goes to the platform mass."""
        base = cls(**overrides)
        wheels = base.mass_active_wheel + base.mass_passive_wheels
        return replace(base, mass_platform=TABLE1_TOTAL_MASS - wheels)

    @classmethod
    def from_values(cls, values: dict[str, object]) -> PlatformParameters:
        """Build from a parameter dictionary, ignoring names that are not fields."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in values.items() if k in names})


def reason_invalid(parameters: PlatformParameters) -> str | None:
    """Why these parameters give no usable model (a division by zero, a NaN), or None.

    The node's parameter table enforces tighter ranges; this guards direct library users
    such as the simulator and the validation scripts.
    """
    p = parameters
    if p.inertia_form not in INERTIA_FORMS:
        return f'inertia_form must be one of {INERTIA_FORMS}, got {p.inertia_form!r}'
    numbers = {f.name: getattr(p, f.name) for f in fields(p) if f.name != 'inertia_form'}
    for name, value in numbers.items():
        if not math.isfinite(value):
            return f'{name} must be finite, got {value!r}'
    for name in ('mass_platform', 'mass_active_wheel', 'mass_passive_wheels', 'inertia_robot',
                 'inertia_ball', 'inertia_roller', 'rolling_resistance',
                 'roller_viscous_friction', 'roller_coulomb_friction'):
        if numbers[name] < 0.0:
            return f'{name} must not be negative, got {numbers[name]!r}'
    for name in ('ball_radius', 'traction_coefficient', 'active_wheel_load_share'):
        if numbers[name] <= 0.0:
            return f'{name} must be positive, got {numbers[name]!r}'
    if p.total_mass <= 0.0:
        # H = M_eff JᵀJ + I_W I₂ is positive definite for any invertible J once M > 0.
        return f'the total mass must be positive, got {p.total_mass!r} kg'
    if abs(p.slope_angle) >= math.pi / 2:
        return f'|slope_angle| must be below π/2 (a wall is no floor), got {p.slope_angle!r}'
    return None


def smooth_sign(roller_speeds: np.ndarray) -> np.ndarray:
    """σ(w) = tanh(w / :data:`COULOMB_SMOOTHING_SPEED`): the sign of w, smooth through rest.

    Odd, |σ| < 1 and σ(w) w ≥ 0, so the Coulomb term never feeds energy in.
    """
    return np.tanh(np.asarray(roller_speeds, dtype=float) / COULOMB_SMOOTHING_SPEED)


@dataclass(frozen=True)
class TractionState:
    """Floor force through the ball [N], the most it can grip [N], and the margin [-]."""

    floor_force: np.ndarray
    grip_limit: float
    margin: float


class PlatformModel:
    """Inverse and forward dynamics of the platform for one geometry and parameter set."""

    def __init__(self, kinematics: RollerKinematics, parameters: PlatformParameters) -> None:
        reason = reason_invalid(parameters)
        if reason:
            raise ValueError(reason)
        self.kinematics = kinematics
        self.parameters = parameters
        p = parameters
        self.total_mass = p.total_mass
        if p.inertia_form == 'rolling':
            self.effective_mass = p.total_mass + p.inertia_ball / p.ball_radius ** 2
        else:
            self.effective_mass = p.total_mass
        jacobian = kinematics.jacobian
        self.inertia_matrix = self.effective_mass * jacobian.T @ jacobian + \
            p.inertia_roller * np.eye(2)
        self.inverse_inertia_matrix = np.linalg.inv(self.inertia_matrix)
        #: Whether the drive trains lose anything (b or c above 0).
        self.has_friction = p.roller_viscous_friction > 0.0 or p.roller_coulomb_friction > 0.0
        weight = p.total_mass * GRAVITY
        self.gravity_force = weight * math.sin(p.slope_angle)
        self.normal_force = weight * math.cos(p.slope_angle)
        self.grip_limit = p.traction_coefficient * p.active_wheel_load_share * self.normal_force

    def uphill_direction(self, heading: float) -> np.ndarray:
        """Return u = Rot(θ)ᵀ (cos ψ, sin ψ): the uphill unit vector in base_link."""
        relative = self.parameters.slope_direction - heading
        return np.array([math.cos(relative), math.sin(relative)])

    def resisting_force(self, body_velocity: np.ndarray, heading: float) -> np.ndarray:
        """F_res [N] in base_link that the drive must supply to hold or keep the speed."""
        v = np.asarray(body_velocity, dtype=float)
        speed = math.hypot(v[0], v[1])
        rolling_direction = v / max(speed, ROLLING_RESISTANCE_SPEED_EPSILON)
        return (self.gravity_force * self.uphill_direction(heading) +
                self.parameters.rolling_resistance * self.normal_force * rolling_direction)

    def friction_torque(self, roller_speeds: np.ndarray) -> np.ndarray:
        """τ_f = b w + c σ(w): what each roller's drive train loses [N·m at the roller]."""
        return self.friction_with_slope(roller_speeds)[0]

    def friction_with_slope(self, roller_speeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return (τ_f, ∂τ_f/∂w) per roller [N·m, N·m·s/rad], ∂τ_f/∂w = b + c (1 − σ²) / w_s.

        What an implicit integrator of τ_f needs, σ evaluated once for both.
        """
        w = np.asarray(roller_speeds, dtype=float)
        sign = smooth_sign(w)
        b = self.parameters.roller_viscous_friction
        c = self.parameters.roller_coulomb_friction
        return b * w + c * sign, b + c * (1.0 - sign * sign) / COULOMB_SMOOTHING_SPEED

    def inverse_dynamics(self, roller_speeds: np.ndarray, roller_accelerations: np.ndarray,
                         heading: float = 0.0) -> np.ndarray:
        """τ = H ẇ + Jᵀ F_res + τ_f: the torque at each roller [N·m] for the desired motion."""
        body_velocity = self.kinematics.body_velocity(roller_speeds)
        return (self.inertia_matrix @ np.asarray(roller_accelerations, dtype=float) +
                self.kinematics.jacobian.T @ self.resisting_force(body_velocity, heading) +
                self.friction_torque(roller_speeds))

    def forward_dynamics(self, roller_torques: np.ndarray, roller_speeds: np.ndarray,
                         heading: float = 0.0) -> np.ndarray:
        """ẇ = H⁻¹ (τ − Jᵀ F_res − τ_f): roller accelerations [rad/s²] under the torques."""
        body_velocity = self.kinematics.body_velocity(roller_speeds)
        generalised = (np.asarray(roller_torques, dtype=float) -
                       self.kinematics.jacobian.T @ self.resisting_force(body_velocity, heading) -
                       self.friction_torque(roller_speeds))
        return self.inverse_inertia_matrix @ generalised

    def kinetic_energy(self, roller_speeds: np.ndarray) -> float:
        """K = ½ wᵀ H w [J]."""
        w = np.asarray(roller_speeds, dtype=float)
        return 0.5 * float(w @ self.inertia_matrix @ w)

    def traction(self, roller_speeds: np.ndarray, roller_accelerations: np.ndarray,
                 heading: float = 0.0) -> TractionState:
        """F_f = M a + F_res against μ_T λ M g cos β; a margin below 0 means the ball slips."""
        body_velocity = self.kinematics.body_velocity(roller_speeds)
        body_acceleration = self.kinematics.body_velocity(roller_accelerations)
        floor_force = (self.total_mass * body_acceleration +
                       self.resisting_force(body_velocity, heading))
        margin = 1.0 - float(np.hypot(*floor_force)) / self.grip_limit
        return TractionState(floor_force, self.grip_limit, margin)
