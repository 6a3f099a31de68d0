"""The line each drive really drew in each SYNC period, from the driver's CAN log.

In cyclic synchronous velocity a drive takes, at each SYNC, the newest target it holds and
goes to it in a line over the period; the feedback it sends on the next SYNC is sampled
where that line ends. So the velocity demand at a joint_states sample is the target its
drive took at the SYNC before: the last RPDO1 sent to it before that SYNC, as the CAN log
(``can_log_file``) holds it. A setpoint that came after its SYNC is not in that target, and
its lateness is not counted as tracking error.

A period's line is the excitation's own when its target is the setpoint after the one the
SYNC before took: each target is matched to the newest /roller_setpoints message, stamped
before its SYNC, whose speeds give both drives' 0x60FF exactly. Otherwise (a SYNC that
kept its target, a line through two setpoints, a target no setpoint had) or where the
period itself was more than ``jitter_limit`` off the median, the machine broke it: the
drives then draw a line the model did not plan, its steps double and its torque at the
drive's limit (doc/identify.md), whatever the model.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from omniball_dynamics.identification.samples import JointSamples
from omniball_driver.drive.units import DriveUnits

from benchmarks.can_log import read_frames, rpdo1_frames, sync_times


@dataclass(frozen=True)
class DriveLines:
    """Per joint_states sample: its drives' demand and whether its period was broken.

    ``demand`` [rad/s], one column per drive (NaN where no SYNC of the log came before);
    ``broken``: the line of the period ending at the sample was not one setpoint's own, or
    the period was off; ``matched``: the sample's stamp met a SYNC of the log; ``syncs``
    [s]: the times of the log's SYNCs, as the drives had them.
    """

    demand: np.ndarray
    broken: np.ndarray
    matched: np.ndarray
    syncs: np.ndarray


def periods_off(stamps: np.ndarray, limit: float) -> np.ndarray:
    """Return which SYNC periods between ``stamps`` [ns] were over ``limit`` [s] off median."""
    periods = np.diff(stamps)
    return np.abs(periods - np.median(periods)) > limit * 1e9


def targets_at_syncs(log: Path, node_ids: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Return the SYNC times [s] of the log and each drive's 0x60FF taken at each (columns).

    The target taken is the last RPDO1 sent to the drive before the SYNC; 0 before any.
    """
    frames = read_frames(log)
    syncs = np.array(sync_times(frames))
    columns = []
    for node_id in node_ids:
        sent = rpdo1_frames(frames, node_id)
        times = np.array([frame.timestamp for frame in sent])
        values = np.array([frame.target_velocity for frame in sent], dtype=np.int64)
        index = np.searchsorted(times, syncs, side='left') - 1
        columns.append(np.where(index >= 0, values[np.clip(index, 0, None)], 0))
    return syncs, np.stack(columns, axis=1)


def setpoint_taken(syncs: np.ndarray, targets: np.ndarray, setpoints: JointSamples,
                   units: DriveUnits) -> np.ndarray:
    """Return, per SYNC, the index of the setpoint whose target it took (-1: none had it)."""
    by_target: dict[tuple[int, ...], list[int]] = {}
    for index in np.argsort(setpoints.stamps_ns, kind='stable'):
        speeds = setpoints.velocities[index]
        if np.all(np.isfinite(speeds)):
            key = tuple(units.target_velocity(float(speed)) for speed in speeds)
            by_target.setdefault(key, []).append(index)
    stamps = setpoints.stamps_ns * 1e-9
    # Per target, its setpoints' stamps, in order.
    stamps_of = {key: stamps[indices] for key, indices in by_target.items()}
    taken = np.full(len(syncs), -1, dtype=np.int64)
    for k, (sync, target) in enumerate(zip(syncs, targets)):
        key = tuple(int(value) for value in target)
        if key in by_target:
            before = int(np.searchsorted(stamps_of[key], sync, side='left'))
            if before:
                taken[k] = by_target[key][before - 1]
    return taken


def drive_lines(log: Path, joints: JointSamples, setpoints: JointSamples,
                units: DriveUnits, node_ids: tuple[int, ...], jitter_limit: float,
                interpolating: bool = True) -> DriveLines:
    """Return the demand and the broken periods of each sample of ``joints``.

    ``jitter_limit`` [s]: a period (between two joint_states stamps, which are SYNC times)
    further than this off the median is broken. ``interpolating``: the drives run cyclic
    synchronous velocity; else (profile velocity) a target is the demand at once, and the
    one in force at a sample is the last taken before its own SYNC.
    """
    syncs, targets = targets_at_syncs(log, node_ids)
    taken = setpoint_taken(syncs, targets, setpoints, units)
    stamps = joints.stamps_ns * 1e-9
    period = float(np.median(np.diff(stamps)))
    k = np.clip(np.searchsorted(syncs, stamps), 1, max(len(syncs) - 1, 1))
    k = np.where(np.abs(syncs[k - 1] - stamps) < np.abs(syncs[k] - stamps), k - 1, k)
    matched = np.abs(syncs[k] - stamps) < 0.5 * period
    before = k - 1
    speeds = targets / units.increments_per_radian
    source = before if interpolating else k
    demand = np.where(((source >= 0) & matched)[:, None], speeds[np.clip(source, 0, None)],
                      np.nan)
    own = np.zeros(len(syncs), dtype=bool)          # the line ending at SYNC k + 1
    own[1:] = (taken[1:] >= 0) & (taken[1:] == taken[:-1] + 1)
    broken = ~own[np.clip(before, 0, None)] | (before < 0) | ~matched
    broken[1:] |= periods_off(joints.stamps_ns, jitter_limit)
    # On the bus as well: a SYNC can leave later than the time its set is stamped with (the
    # control thread descheduled between the two), and the drives follow the bus.
    bus_off = np.zeros(len(syncs), dtype=bool)      # the period ending at each SYNC
    bus_off[1:] = periods_off(syncs * 1e9, jitter_limit)
    broken |= bus_off[k]
    broken[1:] |= np.diff(k) != 1                   # a SYNC without its sample between
    return DriveLines(demand, broken, matched, syncs)
