"""How ``make identify`` tells a run the machine disturbed (benchmarks/identify.py).

Without ROS: SYNC stamps and setpoint stamps made by hand, each count derived from how they
were made.
"""

from __future__ import annotations

import numpy as np

from benchmarks.identify import (RECOVERY_PERIODS, UNDISTURBED_SHARE, disturbance,
                                 disturbed_samples, jittered_share)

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


def test_disturbance_succeeds_judging_by_the_larger_share():
    quiet = {'jittered_share': 0.004, 'disturbed': 12, 'samples': 9000}
    busy = {'jittered_share': 0.004, 'disturbed': 300, 'samples': 9000}
    assert disturbance(quiet) == 0.004 <= UNDISTURBED_SHARE
    assert disturbance(busy) == 300 / 9000 > UNDISTURBED_SHARE
