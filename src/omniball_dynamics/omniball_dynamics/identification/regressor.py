"""The platform model as a regressor, τ = Y(w, ẇ) θ, and which θ the rollers can identify.

DESIGN §3 and §3a give, per roller i (j the other one), on a level floor (β = 0)::

    τ_i = H_ii ẇ_i + H_ij ẇ_j + (Jᵀ F_res)_i + b w_i + c σ(w_i)
    H   = M_eff JᵀJ + I_W I₂,   JᵀJ = R² [[1, cos 2α], [cos 2α, 1]],   M_eff = M + I_M / r²
    Jᵀ F_res = C_rr M g · Jᵀ v̂(w)

so τ is linear in five products of the physical parameters, one column of Y each:

=================  ===============================  ==========================  ==========
quantity           what it is                       column of Y (row i)         unit
=================  ===============================  ==========================  ==========
roller_inertia     H_ii = M_eff R² + I_W            ẇ_i                         kg·m²
effective_mass     M_eff = M + I_M / r²             R² cos 2α ẇ_j               kg
rolling_force      C_rr M g                         (Jᵀ v̂)_i                    N
viscous_friction   b                                w_i                         N·m·s/rad
coulomb_friction   c                                σ(w_i)                      N·m
=================  ===============================  ==========================  ==========

At α = π/4, cos 2α = 0: the effective_mass column is zero and H = H_ii I₂. Then M, I_M and
I_W reach the torques only through H_ii = (M + I_M/r²) R² + I_W, and no motion separates
them: the fit gives H_ii, and splitting it needs M (weighed) and I_M (the ball's, from its
mass and size); I_W is what remains. Likewise C_rr and M enter only as C_rr M g, split by M.
M is nowhere else: the feedforward, which needs exactly these products, is the same for any
split that keeps them.

Each column must also be excited: it must have energy, and differ from the other columns
(the part of it no combination of them explains). A quantity whose column fails is not
identifiable from that run, and the motion that would excite it is named
(:data:`MOTION_HINTS`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from omniball_dynamics.platform_model import (GRAVITY, ROLLING_RESISTANCE_SPEED_EPSILON,
                                              PlatformModel, smooth_sign)
from omniball_kinematics.roller_kinematics import RollerKinematics

#: Below this |cos 2α| the rollers' inertia coupling is taken as absent (α = π/4).
COUPLING_EPSILON = 1e-6


@dataclass(frozen=True)
class Quantity:
    """One column of Y: its name, what it is made of, and its unit."""

    name: str
    meaning: str
    unit: str


QUANTITIES: dict[str, Quantity] = {q.name: q for q in (
    Quantity('roller_inertia', '(M + I_M/r²) R² + I_W: roller-space inertia H_ii', 'kg*m^2'),
    Quantity('effective_mass', 'M + I_M/r²: effective mass (inertia coupling of the rollers)',
             'kg'),
    Quantity('rolling_force', 'C_rr M g: rolling-resistance force', 'N'),
    Quantity('viscous_friction', 'b: roller_viscous_friction', 'N*m*s/rad'),
    Quantity('coulomb_friction', 'c: roller_coulomb_friction', 'N*m'),
)}

#: What motion excites each quantity's column, for the user whose run did not.
MOTION_HINTS: dict[str, str] = {
    'roller_inertia': 'accelerate and brake: vary the speed at 0.2-2 Hz',
    'effective_mass': 'accelerate one roller while the other is steady',
    'rolling_force': 'drive in directions between the rollers\' axes (x and y together, '
                     'with changing direction), not only along one roller',
    'viscous_friction': 'drive at several speeds, slow and fast, in both directions',
    'coulomb_friction': 'reverse each roller often and dwell at low speed as well as high',
}

#: A column whose part independent of the others is below this share of its norm is taken
#: as not excited (1/√VIF; 0.05 means the others explain 99.75 % of its energy).
MIN_INDEPENDENCE = 0.05
#: Least RMS of each column for it to count as excited, in its own unit: ẇ [rad/s²],
#: R² cos 2α ẇ [m²/s²], Jᵀv̂ [m] (R/√2 at most), w [rad/s], σ [-]. Roughly what a 0.1 m/s²,
#: 0.1 m/s motion of this robot gives; below it the noise of a drive's torque dominates.
MIN_COLUMN_RMS: dict[str, float] = {
    'roller_inertia': 2.0,
    'effective_mass': 2.0 * 6.25e-4 * 0.1,
    'rolling_force': 0.005,
    'viscous_friction': 2.0,
    'coulomb_friction': 0.2,
}


class Regressor:
    """Y(w, ẇ) for one geometry on a level floor.

    :param kinematics: R and α of the robot.
    """

    def __init__(self, kinematics: RollerKinematics) -> None:
        self.kinematics = kinematics
        self.coupling = math.cos(2.0 * kinematics.roller_angle)
        names = ['roller_inertia', 'rolling_force', 'viscous_friction', 'coulomb_friction']
        if abs(self.coupling) > COUPLING_EPSILON:
            names.insert(1, 'effective_mass')
        #: The quantities the model has columns for, in column order.
        self.names: tuple[str, ...] = tuple(names)

    @property
    def combined(self) -> bool:
        """Whether M_eff and I_W enter only as H_ii (α = π/4)."""
        return 'effective_mass' not in self.names

    def columns(self, speeds: np.ndarray, accelerations: np.ndarray) -> np.ndarray:
        """Y for N samples of both rollers: shape (N, 2, p), p = len(names)."""
        w = np.asarray(speeds, dtype=float)
        dw = np.asarray(accelerations, dtype=float)
        velocity = self.kinematics.body_velocity(w)
        speed = np.maximum(np.hypot(velocity[:, 0], velocity[:, 1]),
                           ROLLING_RESISTANCE_SPEED_EPSILON)
        rolling = (velocity / speed[:, None]) @ self.kinematics.jacobian   # rows: Jᵀ v̂
        by_name = {
            'roller_inertia': dw,
            'effective_mass': self.kinematics.roller_radius ** 2 * self.coupling * dw[:, ::-1],
            'rolling_force': rolling,
            'viscous_friction': w,
            'coulomb_friction': smooth_sign(w),
        }
        return np.stack([by_name[name] for name in self.names], axis=2)

    def parameters_of(self, model: PlatformModel) -> np.ndarray:
        """θ of a model (level floor): what the configured parameters predict."""
        p = model.parameters
        values = {
            'roller_inertia': float(model.inertia_matrix[0, 0]),
            'effective_mass': model.effective_mass,
            'rolling_force': p.rolling_resistance * model.total_mass * GRAVITY,
            'viscous_friction': p.roller_viscous_friction,
            'coulomb_friction': p.roller_coulomb_friction,
        }
        return np.array([values[name] for name in self.names])


@dataclass(frozen=True)
class ExcitationCheck:
    """How well a run excites each column.

    RMS in the column's unit, and the share of it that the other columns do not explain
    (1 = orthogonal to them, 0 = collinear).
    """

    rms: dict[str, float]
    independence: dict[str, float]

    def shortfalls(self) -> list[str]:
        """Return the reasons, one per quantity the run does not identify.

        Each comes with the motion that would identify it. The list is empty when every
        column is excited.
        """
        reasons = []
        for name, rms in self.rms.items():
            independence = self.independence[name]
            if rms < MIN_COLUMN_RMS[name]:
                reasons.append(f'{name} ({QUANTITIES[name].meaning}) is not excited: its '
                               f'column has RMS {rms:.3g}, below {MIN_COLUMN_RMS[name]:g}; '
                               f'{MOTION_HINTS[name]}')
            elif independence < MIN_INDEPENDENCE:
                reasons.append(f'{name} ({QUANTITIES[name].meaning}) cannot be told from the '
                               f'other terms: only {independence:.1%} of its column is its '
                               f'own (needs {MIN_INDEPENDENCE:.0%}); {MOTION_HINTS[name]}')
        return reasons


def check_excitation(names: tuple[str, ...], rows: np.ndarray) -> ExcitationCheck:
    """Column RMS and independence of a stacked regressor ``rows`` (n, p).

    The independence of column k is ‖(I − P₋ₖ) y_k‖ / ‖y_k‖, P₋ₖ the projection on the
    other columns: the residual of y_k's own least-squares fit by them.
    """
    count = rows.shape[0]
    norms = np.sqrt(np.einsum('ij,ij->j', rows, rows))
    rms = norms / math.sqrt(count)
    independence = np.zeros(len(names))
    for k in np.flatnonzero(norms > 0.0):
        column = rows[:, k] / norms[k]
        others = np.delete(rows, k, axis=1)
        others = others[:, np.any(others != 0.0, axis=0)]
        if others.shape[1] == 0:
            independence[k] = 1.0
            continue
        fit, *_ = np.linalg.lstsq(others, column, rcond=None)
        independence[k] = float(np.linalg.norm(column - others @ fit))
    return ExcitationCheck(dict(zip(names, rms.tolist())),
                           dict(zip(names, independence.tolist())))
