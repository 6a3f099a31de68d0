"""The paper's printed equations that are wrong, and what the code uses instead.

For each, a number that shows the difference (DESIGN §2–3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from omniball_dynamics.platform_model import PlatformModel, PlatformParameters
from omniball_dynamics.slope_torque import printed_slope_torque
from omniball_kinematics.roller_kinematics import RollerKinematics, rotation
from omniball_kinematics.sheth_uicker_frames import (PlatformGeometry, caster_to_contact,
                                                     chain_closure_error,
                                                     printed_caster_to_contact)
from omniball_sim.validation.kinematic_validation import printed_eq10_jacobian


@dataclass(frozen=True)
class Erratum:
    """One printed equation, its replacement, and the check that tells them apart."""

    key: str
    where: str
    printed: str
    used_instead: str
    check: str
    printed_value: float
    corrected_value: float
    unit: str


def compute_errata(kinematics: RollerKinematics, parameters: PlatformParameters,
                   geometry: PlatformGeometry, slope_angle: float) -> list[Erratum]:
    """Every erratum with its numeric check, for the given geometry and parameters."""
    r = kinematics.roller_radius
    alpha = kinematics.roller_angle
    errata = []

    printed_j = printed_eq10_jacobian(r, alpha)
    sideways = np.array([-10.0, 10.0])
    errata.append(Erratum(
        'eq10', 'Eq. 10', 'vy = -w1 R sin(-α) + w2 R sin α',
        'vy = w1 R sin(-α) + w2 R sin α (as Eq. 12 prints it)',
        'vy [m/s] for w = (-10, 10) rad/s (rollers opposed: pure sideways motion)',
        float((printed_j @ sideways)[1]), float(kinematics.body_velocity(sideways)[1]), 'm/s'))
    errata.append(Erratum(
        'eq10_det', 'Eq. 10 / Eq. 16', 'det J = R² (with Eq. 10 as printed J is singular)',
        'det J = R² sin 2α', 'det J [m²] at the configured α',
        float(np.linalg.det(printed_j)), float(np.linalg.det(kinematics.jacobian)), 'm²'))

    eq7 = printed_caster_to_contact(geometry, 3)[:3, :3]
    errata.append(Erratum(
        'eq7', 'Eq. 7', 'rotation block [[√2/2, √2/2], [√2/2, -√2/2]]',
        'ᴸ³T_O = (ᴿT_L3)⁻¹ ᴿT_O, a proper rotation',
        'determinant of the rotation block', float(np.linalg.det(eq7)),
        float(np.linalg.det(caster_to_contact(geometry, 3)[:3, :3])), ''))
    worst_printed = max(chain_closure_error(geometry, i, printed=True) for i in (1, 2, 3, 4))
    worst_derived = max(chain_closure_error(geometry, i) for i in (1, 2, 3, 4))
    errata.append(Erratum(
        'eq5_8', 'Eq. 5–8', 'translations (±m_a, ±m_b, l_a - l_b)',
        'ᴸⁱT_O = (ᴿT_Li)⁻¹ ᴿT_O, closing every chain R → Li → O',
        'worst distance between O reached through a caster and O itself',
        worst_printed, worst_derived, 'm'))

    # Eq. 17: forward in base_link at heading 90° must move along odom +y.
    forward = np.array([1.0, 0.0])
    errata.append(Erratum(
        'eq17', 'Eq. 17', 'Rot(θ) v_world = J w', 'Rot(θ)ᵀ v_world = J w (REP 103 yaw)',
        'odom y velocity [m/s] of 1 m/s forward at heading 90°',
        float((rotation(math.pi / 2).T @ forward)[1]),
        float((rotation(math.pi / 2) @ forward)[1]), 'm/s'))

    model = PlatformModel(kinematics, replace(parameters, slope_angle=slope_angle,
                                              slope_direction=0.0))
    printed = printed_slope_torque(np.array([slope_angle]), parameters)
    hold = model.inverse_dynamics(np.zeros(2), np.zeros(2))
    errata.append(Erratum(
        'torque_units', '§5.2 τ_i', '½ m g (…)/h — a force [N] added to I_w α_i [N·m]',
        'τ = H ẇ + Jᵀ F_res: the gravity force times the lever arm R',
        f'holding torque per roller straight uphill at β = {math.degrees(slope_angle):.0f}°',
        float(printed.gravity_term[0, 0]), float(hold[0]), 'N vs N·m'))
    errata.append(Erratum(
        'friction_term', '§5.2 τ_i', '+ μ_T F_n, added to the torque',
        'μ_T λ M g cos β is the grip limit of the ball (traction margin), not a load',
        f'printed μ_T F_n against the corrected rolling-resistance torque at β = '
        f'{math.degrees(slope_angle):.0f}° and 0.5 m/s',
        float(printed.friction_term[0, 0]),
        float((model.inverse_dynamics(kinematics.roller_speeds([0.5, 0.0]), np.zeros(2)) -
               hold)[0]), 'N vs N·m'))

    table1 = PlatformModel(kinematics, replace(PlatformParameters.table1(),
                                               slope_angle=slope_angle))
    errata.append(Erratum(
        'mass', '§5.2 vs Table 1', 'M = 10.1 + 0.5 + 0.4 = 11 kg in §5.2; Table 1 says 15 kg',
        'both selectable (mass_platform 10.1 or 14.1 kg); 11 kg by default, as §5.2 computes',
        f'holding torque per roller at β = {math.degrees(slope_angle):.0f}° [N·m]: '
        '11 kg (printed) vs 15 kg',
        float(hold[0]), float(table1.inverse_dynamics(np.zeros(2), np.zeros(2))[0]), 'N·m'))

    paper_form = PlatformModel(kinematics, replace(parameters, inertia_form='paper_eq22'))
    rolling = PlatformModel(kinematics, replace(parameters, inertia_form='rolling'))
    errata.append(Erratum(
        'eq22', 'Eq. 22', '½ (I_R + I_M) ω²: ball inertia on the yaw rate, which stays 0',
        '½ I_M (|v|/r)²: the ball rolls, M_eff = M + I_M/r²',
        'H₁₁ [kg·m²], the inertia each roller accelerates',
        float(paper_form.inertia_matrix[0, 0]), float(rolling.inertia_matrix[0, 0]), 'kg·m²'))
    return errata
