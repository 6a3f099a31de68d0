"""What the slip detector reports: the state of the contact and why it refused IMU input.

The detector itself is :mod:`omniball_dynamics.slip_detector`. Its readers need only these
values: dynamics_node hands the fused velocity to the odometry while the rollers are
refused, logs each change of state and reports the status on /diagnostics.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np


class SlipState(Enum):
    """What the detector knows of the contact."""

    NOT_MEASURED = 'cannot be measured'
    GRIP = 'false'
    SLIPPING = 'true'


class ImuFault(Enum):
    """Why an IMU sample was refused by the detector."""

    NON_FINITE = 'non_finite'
    FROZEN = 'frozen'
    OUT_OF_ORDER = 'out_of_order'


@dataclass(frozen=True)
class SlipStatus:
    """The detector after its last sample.

    :ivar reason: why slip cannot be measured ('' while it can).
    :ivar velocity: the fused platform velocity in base_link [m/s].
    :ivar velocity_covariance: its 2×2 covariance [m²/s²].
    :ivar bias: b, the in-plane reading at rest (accelerometer bias + slope) [m/s², base_link].
    :ivar slip_speed: |J w − v| at the last roller sample [m/s] (0 when not measured).
    :ivar innovation: d of the last roller sample [σ].
    :ivar events: slip events so far.
    :ivar slip_duration: total time slipping so far, the current event included [s].
    :ivar last_duration: length of the last event that ended [s], 0 before one.
    :ivar rollers_refused: the last roller sample was outside the gate (or the ball slips):
        the fused velocity is then the better one to integrate.
    """

    state: SlipState
    reason: str
    velocity: tuple[float, float]
    velocity_covariance: np.ndarray
    bias: tuple[float, float]
    slip_speed: float
    innovation: float
    events: int
    slip_duration: float
    last_duration: float
    rollers_refused: bool

    @property
    def slipping(self) -> bool:
        return self.state is SlipState.SLIPPING
