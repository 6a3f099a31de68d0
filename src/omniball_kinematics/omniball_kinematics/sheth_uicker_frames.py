"""Sheth–Uicker frames of the platform (paper §3.1, Eq. 1–8).

R is the platform reference point, L1…L4 the frames of the four passive ball casters and
O the contact point of the active ball. Eq. 1–4 place Li at (±m_a, ±m_b, l_b) with yaw
π/4, 3π/4, -π/4, -3π/4; that part of the paper is consistent and is built as printed.

Eq. 5–8 as printed are not: Eq. 7's rotation block has determinant -1 (a reflection, not a
rotation), and their translations do not bring the four chains R → Li → O to one point.
Here ᴸⁱT_O is derived as (ᴿT_Li)⁻¹ ᴿT_O, which closes every chain by construction; the
printed matrices are kept in :func:`printed_caster_to_contact` only so that the validation
report can show how far they miss.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Yaw of caster frame Li in R (Eq. 1–4), and the signs of its (x, y) offset.
CASTER_LAYOUT = {
    1: (math.pi / 4, +1.0, +1.0),
    2: (3 * math.pi / 4, +1.0, -1.0),
    3: (-math.pi / 4, -1.0, -1.0),
    4: (-3 * math.pi / 4, -1.0, +1.0),
}


def homogeneous(yaw: float, translation: tuple[float, float, float]) -> np.ndarray:
    """4×4 transform: rotation about z by ``yaw``, then ``translation``."""
    c = math.cos(yaw)
    s = math.sin(yaw)
    transform = np.eye(4)
    transform[:2, :2] = [[c, -s], [s, c]]
    transform[:3, 3] = translation
    return transform


def invert_transform(transform: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform, (Rᵀ, -Rᵀ p)."""
    rotation_t = transform[:3, :3].T
    inverse = np.eye(4)
    inverse[:3, :3] = rotation_t
    inverse[:3, 3] = -rotation_t @ transform[:3, 3]
    return inverse


@dataclass(frozen=True)
class PlatformGeometry:
    """Dimensions of Fig. 6 [m]. The paper gives none; these defaults are assumptions.

    Casters sit inside the 0.705 m × 0.55 m footprint of Table 1; l_b is the height of the
    caster frames above R and l_a the height of the ball contact O above R (so ᴸⁱT_O has the
    z offset l_a - l_b that Eq. 5–8 print).
    """

    m_a: float = 0.30
    m_b: float = 0.225
    l_a: float = -0.10
    l_b: float = -0.08


def caster_frame(geometry: PlatformGeometry, caster: int) -> np.ndarray:
    """ᴿT_Li, Eq. 1–4."""
    yaw, sign_x, sign_y = CASTER_LAYOUT[caster]
    return homogeneous(yaw, (sign_x * geometry.m_a, sign_y * geometry.m_b, geometry.l_b))


def contact_frame(geometry: PlatformGeometry) -> np.ndarray:
    """ᴿT_O: the ball contact under the platform centre, axes parallel to R."""
    return homogeneous(0.0, (0.0, 0.0, geometry.l_a))


def caster_to_contact(geometry: PlatformGeometry, caster: int) -> np.ndarray:
    """ᴸⁱT_O = (ᴿT_Li)⁻¹ ᴿT_O, the corrected Eq. 5–8."""
    return invert_transform(caster_frame(geometry, caster)) @ contact_frame(geometry)


def printed_caster_to_contact(geometry: PlatformGeometry, caster: int) -> np.ndarray:
    """Eq. 5–8 exactly as the paper prints them (erratum: see the module docstring)."""
    h = math.sqrt(2.0) / 2.0
    m_a, m_b, dz = geometry.m_a, geometry.m_b, geometry.l_a - geometry.l_b
    printed = {
        1: ([[h, h], [-h, h]], (m_a, -m_b)),
        2: ([[-h, h], [-h, -h]], (m_a, m_b)),
        3: ([[h, h], [h, -h]], (-m_a, -m_b)),
        4: ([[-h, -h], [h, -h]], (-m_a, m_b)),
    }
    block, (x, y) = printed[caster]
    transform = np.eye(4)
    transform[:2, :2] = block
    transform[:3, 3] = (x, y, dz)
    return transform


def chain_closure_error(geometry: PlatformGeometry, caster: int, printed: bool = False) -> float:
    """Distance [m] between O reached through R → Li → O and ᴿT_O's own origin."""
    to_contact = (printed_caster_to_contact if printed else caster_to_contact)(geometry, caster)
    through_caster = caster_frame(geometry, caster) @ to_contact
    return float(np.linalg.norm(through_caster[:3, 3] - contact_frame(geometry)[:3, 3]))
