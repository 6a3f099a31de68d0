"""The paper's §5.2 slope-torque curve, as printed and as corrected (DESIGN §3).

§5.2 climbs a slope of inclination β and prints, for each roller,

    τ_i = I_w α_i + ½ m g (X1 + X2 − (X1 + X2) cos²β) / h + μ_T F_n,
    h   = √(½X1² + X1 X2 + ½X2² − (½X1² + X1 X2 + ½X2²) cos²β)

with X1, X2 the platform displacements due to each roller and F_n the normal force on the
ball. The paper writes α for the angle inside h and the bracket; it has to be the slope
(Fig. 11): with the roller angle π/4 the bracket would be ½ m g whatever the slope. Since
½X1² + X1 X2 + ½X2² = ½(X1 + X2)², h = (√2/2)|X1 + X2| |sin β| is the height gained, and the
bracket is m g ∂h/∂X1 = (√2/2) m g |sin β| sign(X1 + X2): a force [N], like μ_T F_n. So the
printed τ adds N to N·m, the square root loses the sign of β (a downhill pull reads as a
load), and μ_T F_n is the most the floor can grip, not a resistance the motor overcomes.

The corrected curve is the model's inverse dynamics τ = H ẇ + Jᵀ F_res + τ_f (PlatformModel):
holding straight uphill at α = π/4 gives τ1 = τ2 = (√2/2) R M g sin β, the printed gravity
term times the lever arm R it lacks. Everything is returned as arrays over β for plotting.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from omniball_dynamics.platform_model import GRAVITY, PlatformModel, PlatformParameters
from omniball_kinematics.roller_kinematics import RollerKinematics


@dataclass(frozen=True)
class PrintedSlopeTorque:
    """§5.2's τ_i term by term, shape (N, 2): one row per slope angle, one column per roller.

    :ivar inertia_term: I_w α_i [N·m].
    :ivar gravity_term: ½ m g (…)/h [N] — a force, as printed; the same for both rollers.
    :ivar friction_term: μ_T F_n [N] — the grip limit, as printed; the same for both rollers.
    :ivar total: their sum, in the paper's mixed units.
    """

    inertia_term: np.ndarray
    gravity_term: np.ndarray
    friction_term: np.ndarray
    total: np.ndarray


@dataclass(frozen=True)
class SlopeTorqueCurve:
    """The printed and the corrected torques over a range of slope angles.

    :ivar slope_angles: β [rad], shape (N,).
    :ivar printed: the paper's formula term by term (:class:`PrintedSlopeTorque`).
    :ivar torque: corrected τ = H ẇ + Jᵀ F_res at each roller [N·m], shape (N, 2).
    :ivar gravity_torque: its slope part Jᵀ (M g sin β u) [N·m], shape (N, 2).
    :ivar grip_limit: μ_T λ M g cos β [N], shape (N,).
    :ivar traction_margin: 1 − |F_f| / grip limit [-], shape (N,); below 0 the ball slips.
    """

    slope_angles: np.ndarray
    printed: PrintedSlopeTorque
    torque: np.ndarray
    gravity_torque: np.ndarray
    grip_limit: np.ndarray
    traction_margin: np.ndarray


def printed_slope_torque(slope_angles: np.ndarray, parameters: PlatformParameters,
                         roller_accelerations: tuple[float, float] = (0.0, 0.0),
                         displacements: tuple[float, float] = (1.0, 1.0)) -> PrintedSlopeTorque:
    """Evaluate §5.2's τ_i literally, h included, for each β.

    :param slope_angles: β [rad].
    :param parameters: m is the total mass M, F_n the ball's share λ M g cos β of the weight.
    :param roller_accelerations: (α_1, α_2) [rad/s²] of the printed I_w α_i.
    :param displacements: (X1, X2) [m], the arc each roller has driven (R φ_i); the bracket
        depends only on the sign of X1 + X2. Where h = 0 (β = 0, or X1 + X2 = 0: a sideways
        climb, which the printed h does not see) it takes 0, its limit at β → 0.
    """
    beta = np.asarray(slope_angles, dtype=float).reshape(-1)
    mass = parameters.total_mass
    x1, x2 = displacements
    half_square = 0.5 * x1 ** 2 + x1 * x2 + 0.5 * x2 ** 2
    cos_squared = np.cos(beta) ** 2
    height = np.sqrt(np.maximum(half_square - half_square * cos_squared, 0.0))
    numerator = 0.5 * mass * GRAVITY * ((x1 + x2) - (x1 + x2) * cos_squared)
    gravity_term = np.divide(numerator, height, out=np.zeros_like(beta), where=height > 0.0)
    normal_force = parameters.active_wheel_load_share * mass * GRAVITY * np.cos(beta)
    friction_term = parameters.traction_coefficient * normal_force
    inertia_term = np.tile(parameters.inertia_roller * np.asarray(roller_accelerations, float),
                           (beta.size, 1))
    gravity_term = np.column_stack((gravity_term, gravity_term))
    friction_term = np.column_stack((friction_term, friction_term))
    return PrintedSlopeTorque(inertia_term, gravity_term, friction_term,
                              inertia_term + gravity_term + friction_term)


def slope_torque_curve(slope_angles: np.ndarray, kinematics: RollerKinematics,
                       parameters: PlatformParameters, climb_direction: float = 0.0,
                       speed: float = 0.0, acceleration: float = 0.0) -> SlopeTorqueCurve:
    """Return the corrected torque of climbing each slope, beside the printed formula.

    The platform moves along ``climb_direction`` (in base_link; 0 is straight ahead) which is
    also the uphill direction, at ``speed`` [m/s] and ``acceleration`` [m/s²] along it. With
    speed 0 the curve is the torque that holds the platform on the slope (the drive-train
    friction's smooth sign is 0 at rest); with a speed it includes the rolling resistance
    and the drive-train friction b w + c σ(w). The printed formula is evaluated for the same roller
    acceleration and a displacement along the climb.

    :param slope_angles: β [rad]; each must satisfy the model (|β| < π/2).
    :param parameters: everything but ``slope_angle`` and ``slope_direction``, which are set
        per point.
    """
    beta = np.asarray(slope_angles, dtype=float).reshape(-1)
    direction = np.array([math.cos(climb_direction), math.sin(climb_direction)])
    roller_speeds = kinematics.roller_speeds(speed * direction)
    roller_accelerations = kinematics.roller_speeds(acceleration * direction)
    torque = np.empty((beta.size, 2))
    gravity_torque = np.empty((beta.size, 2))
    grip_limit = np.empty(beta.size)
    margin = np.empty(beta.size)
    for index, angle in enumerate(beta):
        # heading 0: the uphill direction in base_link is slope_direction itself.
        model = PlatformModel(kinematics, replace(parameters, slope_angle=float(angle),
                                                  slope_direction=climb_direction))
        torque[index] = model.inverse_dynamics(roller_speeds, roller_accelerations)
        gravity_torque[index] = kinematics.jacobian.T @ (model.gravity_force * direction)
        traction = model.traction(roller_speeds, roller_accelerations)
        grip_limit[index] = traction.grip_limit
        margin[index] = traction.margin
    displacement = kinematics.roller_speeds(direction) * kinematics.roller_radius
    printed = printed_slope_torque(beta, parameters, tuple(roller_accelerations.tolist()),
                                   tuple(displacement.tolist()))
    return SlopeTorqueCurve(beta, printed, torque, gravity_torque, grip_limit, margin)
