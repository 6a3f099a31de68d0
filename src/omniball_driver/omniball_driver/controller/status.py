"""Snapshots the drive controller hands out: feedback per SYNC, and status for diagnostics.

All are immutable copies, safe to read on any thread while the controller goes on.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from omniball_driver.bus.statistics import JitterSummary


class LinkState(Enum):
    """Where the controller is with one drive."""

    UNCONFIGURED = 'waiting for configuration'
    CONFIGURING = 'configuring'
    OPERATIONAL = 'operational'
    LOST = 'lost'
    #: It lacks or refuses what motion needs: tried again at its own boot-up or reset_faults.
    INCOMPATIBLE = 'incompatible'


@dataclass(frozen=True)
class JointFeedback:
    """One drive's measurements at the roller, from the TPDOs of one SYNC.

    :param position: unwrapped roller angle [rad].
    :param velocity: roller speed [rad/s].
    :param effort: roller torque [N·m]; NaN where the drive does not measure it.
    """

    node_id: int
    position: float
    velocity: float
    effort: float


@dataclass(frozen=True)
class Feedback:
    """The TPDO set of one SYNC; ``joints`` has one entry per drive, None where none came.

    :param sync_time: when that SYNC was sent (``time.monotonic``): the drives sampled
        these values then, however late the set was complete.
    """

    sync: int
    joints: tuple[JointFeedback | None, ...]
    sync_time: float = 0.0


@dataclass(frozen=True)
class DriveStatus:
    """One drive as diagnostics show it.

    :param problem: why the drive is not operational (boot error, lost, …), or None.
    :param stalled: a CiA 402 transition the drive did not make in time, or None.
    :param velocity_error: commanded minus measured roller speed [rad/s].
    :param features: (feature, how it works on this drive) of its last configuration.
    :param degraded: the features its last configuration could not set up as designed.
    :param unwatched: configured without any way to notice a dead master.
    """

    node_id: int
    link: LinkState
    nmt_state: str
    cia402_state: str
    last_emcy: str
    fault_latched: bool
    problem: str | None
    stalled: str | None
    warnings: tuple[str, ...]
    velocity_command: float
    velocity_actual: float | None
    velocity_error: float | None
    torque_command: float
    configurations: int
    features: tuple[tuple[str, str], ...]
    degraded: tuple[str, ...]
    unwatched: bool


@dataclass(frozen=True)
class BusStatus:
    """The CAN bus as diagnostics show it.

    :param rejected_frames: ignored received frames per
        :class:`omniball_driver.bus.frame_check.Problem` value.
    :param frames_logged: frames written to the CAN log (None: no log).
    :param log_error: why the CAN log stopped early, or None.
    """

    description: str
    connected: bool
    load_percent: float
    sync_jitter: JitterSummary
    rejected_frames: dict[str, int]
    last_rejected: str | None
    error_frames: int
    reconnects: int
    last_error: str | None
    frames_logged: int | None
    log_error: str | None


@dataclass(frozen=True)
class ControllerStatus:
    """Everything at once.

    :param enable_requested: the drives are wanted in OPERATION ENABLED.
    :param enabled: every drive is OPERATIONAL and in OPERATION ENABLED.
    :param stop_reason: why the drives were last stopped by a fault, or None.
    :param setpoint_timeouts: times a setpoint went stale and was replaced by zero.
    :param control_thread_priority: what the system granted the control thread.
    """

    drives: tuple[DriveStatus, ...]
    bus: BusStatus
    enable_requested: bool
    enabled: bool
    stop_reason: str | None
    setpoint_timeouts: int
    control_thread_priority: str = 'off'
