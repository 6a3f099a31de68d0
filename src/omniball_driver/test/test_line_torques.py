"""The torque of the line a SYNC takes, composed from each setpoint's feedforward.

Values are hand-picked so that each sum can be checked by eye: a line torque is a hold
torque plus the part that accelerates, and a line through two setpoints has both parts.
"""

from __future__ import annotations

import pytest

from omniball_driver.controller.line_torques import HISTORY, LineTorques

S1, S2, S3, S4 = 1_000, 2_000, 3_000, 4_000      # stamps [ns]


def lines_of(*setpoints: tuple[int, float | None, float | None]) -> LineTorques:
    """Return the history of setpoints (stamp, line torque, hold torque), in that order."""
    lines = LineTorques()
    for stamp, line, hold in setpoints:
        lines.setpoint(stamp)
        lines.torque(stamp, hold=hold)
        lines.torque(stamp, line=line)
    return lines


def test_offset_succeeds_giving_one_setpoints_line_torque_as_it_came():
    lines = lines_of((S1, 0.10, 0.02), (S2, 0.12, 0.03))
    assert lines.offset(S1, S2) == pytest.approx(0.12)


def test_offset_succeeds_giving_a_held_target_its_hold_torque():
    # A late setpoint: the SYNC keeps S2 as its target, and the drive holds its speed.
    lines = lines_of((S1, 0.10, 0.02), (S2, 0.12, 0.03))
    assert lines.offset(S2, S2) == pytest.approx(0.03)


def test_offset_succeeds_adding_the_accelerating_parts_of_a_line_through_two_setpoints():
    # From S1 to S3 in one period: hold at S3, 0.04, plus (0.12 − 0.03) for S2 and
    # (0.14 − 0.04) for S3: 0.04 + 0.09 + 0.10 = 0.23 N·m.
    lines = lines_of((S1, 0.10, 0.02), (S2, 0.12, 0.03), (S3, 0.14, 0.04))
    assert lines.offset(S1, S3) == pytest.approx(0.23)


def test_offset_fails_without_every_part_of_the_line():
    # No hold torques at all (a feedforward source that publishes line torques only).
    assert lines_of((S1, 0.10, None), (S2, 0.12, None)).offset(S1, S2) is None
    # The line torque of S3 has not come yet.
    lines = lines_of((S1, 0.10, 0.02), (S2, 0.12, 0.03), (S3, None, 0.04))
    assert lines.offset(S1, S3) is None
    assert lines.offset(S1, S2) == pytest.approx(0.12)
    # A start or end it never heard of, or none.
    assert lines.offset(500, S2) is None and lines.offset(S1, S4) is None
    assert lines.offset(None, S2) is None and lines.offset(S1, None) is None
    assert lines.offset(S2, S1) is None


def test_history_fails_to_compose_across_stamps_out_of_order_or_missing():
    lines = lines_of((S1, 0.10, 0.02), (S3, 0.14, 0.04))
    lines.setpoint(S2)                                 # behind S3: the history restarts
    assert lines.offset(S1, S3) is None and lines.offset(S2, S2) is None
    lines.torque(S2, hold=0.03)
    assert lines.offset(S2, S2) == pytest.approx(0.03)
    lines.setpoint(None)                               # an unstamped setpoint
    assert lines.offset(S2, S2) is None
    lines = lines_of((S1, 0.10, 0.02), (S2, 0.12, 0.03))
    lines.torque(None, line=0.0)                       # a zero of no setpoint (a refusal)
    assert lines.offset(S1, S2) is None


def test_history_succeeds_restarting_on_a_torque_for_a_setpoint_it_never_had():
    # dynamics_node's last word, a zero stamped at its shutdown: nothing composed goes out
    # over it.
    lines = lines_of((S1, 0.10, 0.02), (S2, 0.12, 0.03))
    lines.torque(S4, line=0.0)
    assert lines.offset(S1, S2) is None and lines.offset(S2, S2) is None


def test_history_succeeds_forgetting_the_oldest_beyond_its_length():
    lines = lines_of(*((1_000 * (i + 1), 0.1, 0.02) for i in range(HISTORY + 1)))
    assert lines.offset(1_000, 2_000) is None          # S1 fell out
    assert lines.offset(2_000, 3_000) == pytest.approx(0.1)


def test_held_back_succeeds_naming_the_newest_setpoint_whose_line_is_known():
    lines = LineTorques()
    for stamp, speed, line, hold in ((S1, 1.0, 0.10, 0.02), (S2, 1.2, 0.12, 0.03)):
        lines.setpoint(stamp, speed)
        lines.torque(stamp, hold=hold)
        lines.torque(stamp, line=line)
    lines.setpoint(S3, 1.4)                            # its feedforward is on its way
    # From S1, the line to S2 is known: S2 (1.2 rad/s) goes out instead of S3.
    assert lines.held_back(S1, S3) == (S2, 1.2)
    # From S2 only S2 itself: the drive holds its target, with its hold torque.
    assert lines.held_back(S2, S3) == (S2, 1.2)
    lines.torque(S3, hold=0.04)
    assert lines.held_back(S2, S3) == (S2, 1.2)        # the line torque still missing
    lines.torque(S3, line=0.14)
    assert lines.held_back(S1, S3) is None and lines.held_back(S2, S3) is None


def test_held_back_fails_to_wait_where_no_feedforward_comes():
    # Line torques without hold torques: the held target's own torque is unknown.
    lines = LineTorques()
    for stamp, speed in ((S1, 1.0), (S2, 1.2)):
        lines.setpoint(stamp, speed)
        lines.torque(stamp, line=0.1)
    lines.setpoint(S3, 1.4)
    assert lines.held_back(S2, S3) is None
    # Nothing taken yet, or a start or end it never had.
    assert lines.held_back(None, S3) is None and lines.held_back(S2, None) is None
    assert lines.held_back(S2, S4) is None


def history_of(*speeds: float) -> LineTorques:
    """Return the history of setpoints S1, S2, … at ``speeds``, their feedforward unknown."""
    lines = LineTorques()
    for index, speed in enumerate(speeds):
        lines.setpoint(1_000 * (index + 1), speed)
    return lines


def test_due_succeeds_giving_one_setpoint_a_sync():
    lines = history_of(1.0, 1.2, 1.4, 1.6)
    # One new setpoint since the target taken: that one (None: the newest itself).
    assert lines.due(S1, S2) is None and lines.due(S2, S2) is None
    # Two: the older; the newer waits for the SYNC after.
    assert lines.due(S1, S3) == (S2, 1.2)
    # Three: the one before the newest, so that none waits longer than a period.
    assert lines.due(S1, S4) == (S3, 1.4)


def test_due_fails_to_name_a_setpoint_it_cannot_place():
    lines = history_of(1.0, 1.2, 1.4)
    # Nothing taken yet, a zero commanded (no stamp), or a start it never had (forgotten).
    assert lines.due(None, S3) is None and lines.due(S1, None) is None
    assert lines.due(500, S3) is None and lines.due(S1, S4) is None
    lines.setpoint(None)                               # an unstamped setpoint: a restart
    assert lines.due(S1, S3) is None
