"""How ``make identify`` tells a run the machine disturbed (benchmarks/identify.py).

Without ROS: SYNC stamps, setpoints and CAN logs made by hand, each count and demand derived
from how they were made.
"""

from __future__ import annotations

import struct
from pathlib import Path

import can
import numpy as np
import pytest

from omniball_common import cia301
from omniball_driver.drive.units import DriveUnits
from omniball_dynamics.identification.samples import JointSamples

from benchmarks.drive_lines import drive_lines
from benchmarks.identify import RECOVERY_PERIODS, after_broken, disturbance, jittered_share

PERIOD = 10_000_000                       # [ns] the shared file's 100 Hz SYNC


def sync_stamps(count: int) -> np.ndarray:
    return np.arange(count, dtype=np.int64) * PERIOD


def test_jittered_share_succeeds_counting_periods_over_a_millisecond_off():
    stamps = sync_stamps(1001)            # 1000 periods
    stamps[100:] += 1_500_000             # period 100 lasts 11.5 ms
    stamps[500:] += 900_000               # period 500 lasts 10.9 ms: within 1 ms
    stamps[700:] -= 1_200_000             # period 700 lasts 8.8 ms
    assert jittered_share(stamps) == 2 / 1000


def test_after_broken_succeeds_marking_a_broken_period_and_those_after():
    broken = np.zeros(100, dtype=bool)
    broken[[10, 50, 52]] = True
    expected = np.zeros(100, dtype=bool)
    expected[10:11 + RECOVERY_PERIODS] = True
    expected[50:53 + RECOVERY_PERIODS] = True
    assert np.array_equal(after_broken(broken), expected)


SYNC_S = 100.0                            # [s] the first SYNC on the wall clock
UNITS = DriveUnits(4096, 4.0, 0.12)       # the shared file's drives


def speed(k: int) -> float:
    return 0.1 * k                        # [rad/s] roller 1's setpoint k; roller 2's is −


def run_log(path: Path, count: int, late: int, late_sync: int) -> JointSamples:
    """Write a CAN log of ``count`` SYNCs 10 ms apart and the RPDO1s of each setpoint.

    Setpoint k's RPDO1s go 5 ms after SYNC k (setpoint ``late``'s 1 ms after the SYNC after
    it instead), and SYNC ``late_sync`` is 1.5 ms late on the bus. Return the setpoints,
    stamped 4 ms after their SYNC.
    """
    frames = []
    for k in range(count):
        sync = SYNC_S + 0.01 * k + (0.0015 if k == late_sync else 0.0)
        frames.append((sync, cia301.SYNC_COB_ID, b''))
        sent = SYNC_S + 0.01 * (k + 1) + 0.001 if k == late else SYNC_S + 0.01 * k + 0.005
        for node_id, sign in ((1, 1.0), (2, -1.0)):
            target = UNITS.target_velocity(sign * speed(k))
            frames.append((sent, cia301.RPDO1_BASE + node_id, struct.pack('<Hi', 0x0F, target)))
    with can.Logger(str(path)) as log:
        for stamp, can_id, data in sorted(frames):
            log.on_message_received(can.Message(timestamp=stamp, arbitration_id=can_id,
                                                data=data, is_extended_id=False,
                                                is_rx=False))
    stamps = np.array([round((SYNC_S + 0.01 * k + 0.004) * 1e9) for k in range(count)])
    speeds = np.array([[speed(k), -speed(k)] for k in range(count)])
    return JointSamples(stamps, np.zeros_like(speeds), speeds, np.full_like(speeds, np.nan))


def test_drive_lines_succeed_taking_each_drives_demand_from_the_can_log(tmp_path):
    log = tmp_path / 'can.log'
    setpoints = run_log(log, 50, late=20, late_sync=40)
    # joint_states at each SYNC (stamped with the time the driver meant to send it).
    stamps = np.array([round((SYNC_S + 0.01 * k) * 1e9) for k in range(50)])
    still = np.zeros((50, 2))
    joints = JointSamples(stamps, still, still, still)
    lines = drive_lines(log, joints, setpoints, UNITS, (1, 2), jitter_limit=0.001)
    # SYNC k takes setpoint k − 1, and its line ends at SYNC k + 1: the demand at sample k is
    # setpoint k − 2, as the drive has it (0x60FF rounded to increments). Setpoint 20 came
    # after SYNC 21, which kept setpoint 19; SYNC 22 took setpoint 21.
    taken = {k: k - 2 for k in range(2, 50)}
    taken[22], taken[23] = 19, 21
    for k, index in taken.items():
        expected = [UNITS.roller_speed(UNITS.target_velocity(s * speed(index)))
                    for s in (1.0, -1.0)]
        assert lines.demand[k] == pytest.approx(expected, abs=1e-12), k
    # Broken: the first two (no line of a setpoint's own yet), the held SYNC's line and the
    # line through two setpoints (samples 22, 23), and the periods around the SYNC 1.5 ms
    # late on the bus (samples 40 and 41), though the stamps kept their pace.
    assert sorted(np.flatnonzero(lines.broken)) == [0, 1, 22, 23, 40, 41]
    assert lines.matched.all()


def test_disturbance_succeeds_judging_by_the_worst_of_shares_and_stall():
    # Limits: 1 % of periods jittered, 1 % of samples after a broken period, a period of
    # two median periods.
    quiet = {'jittered_share': 0.004, 'disturbed': 12, 'samples': 9000,
             'longest_period': 0.0146, 'median_period': 0.010}
    assert disturbance(quiet) == pytest.approx(0.73)        # 14.6 ms / 2 periods of 10 ms
    busy = {**quiet, 'disturbed': 300}
    assert disturbance(busy) == pytest.approx(300 / 9000 / 0.01)   # 3.3
    stalled = {**quiet, 'longest_period': 0.0342}           # one SYNC 24 ms late
    assert disturbance(stalled) == pytest.approx(0.0342 / 0.020)   # 1.71
