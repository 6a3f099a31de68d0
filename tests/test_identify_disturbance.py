"""How ``make identify`` tells a run the machine disturbed (benchmarks/identify.py).

Without ROS: SYNC stamps and setpoint stamps made by hand, each count derived from how they
were made.
"""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.identify import RECOVERY_PERIODS, disturbance, disturbed_samples, jittered_share

PERIOD = 10_000_000                       # [ns] the shared file's 100 Hz SYNC


def sync_stamps(count: int) -> np.ndarray:
    return np.arange(count, dtype=np.int64) * PERIOD


def test_jittered_share_succeeds_counting_periods_over_a_millisecond_off():
    stamps = sync_stamps(1001)            # 1000 periods
    stamps[100:] += 1_500_000             # period 100 lasts 11.5 ms
    stamps[500:] += 900_000               # period 500 lasts 10.9 ms: within 1 ms
    stamps[700:] -= 1_200_000             # period 700 lasts 8.8 ms
    assert jittered_share(stamps) == 2 / 1000


def test_disturbed_samples_succeed_marking_a_period_with_no_setpoint_and_those_after():
    stamps = sync_stamps(200)
    setpoints = stamps[:-1] + 4_000_000   # one per period, 4 ms after its SYNC
    late = np.delete(setpoints, 50)       # the 51st comes late: into the next period
    late = np.sort(np.append(late, stamps[51] + 1_000_000))
    disturbed = disturbed_samples(stamps, late)
    # Period 50 got none, period 51 two: both broken, and RECOVERY_PERIODS after each.
    expected = np.zeros(200, dtype=bool)
    expected[50:52 + RECOVERY_PERIODS] = True
    assert np.array_equal(disturbed, expected)
    assert not disturbed_samples(stamps, setpoints).any()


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
