"""The control thread's real-time request: granted or refused, and said which."""

from __future__ import annotations

import os
import threading

from omniball_driver.controller.realtime import request_for_this_thread


def in_a_thread(priority: int) -> tuple[str, int, int]:
    """Return the answer, and the scheduling policy and priority the thread then had."""
    seen = []

    def run() -> None:
        answer = request_for_this_thread(priority)
        seen.append((answer, os.sched_getscheduler(0), os.sched_getparam(0).sched_priority))
    thread = threading.Thread(target=run)
    thread.start()
    thread.join()
    return seen[0]


def test_zero_succeeds_leaving_the_thread_as_it_was():
    answer, policy, priority = in_a_thread(0)
    assert answer == 'off' and policy == os.SCHED_OTHER and priority == 0


def test_priority_succeeds_only_as_the_system_grants_it():
    answer, policy, priority = in_a_thread(20)
    if answer.startswith('refused: '):
        # Not root, no CAP_SYS_NICE, no RLIMIT_RTPRIO: the thread runs as before.
        assert policy == os.SCHED_OTHER
    else:
        assert answer == 'SCHED_FIFO 20' and policy == os.SCHED_FIFO and priority == 20
    # Only that thread: this one is still an ordinary thread.
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
