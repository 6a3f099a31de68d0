"""Properties of the driver's decoding and command path, over generated inputs (hypothesis)."""

from __future__ import annotations

import math

import can
from hypothesis import given, settings
from hypothesis import strategies as st
from test_driver_can import Rig

from omniball_driver.bus.frame_check import FrameCheck
from omniball_driver.drive.position_unwrapper import PositionUnwrapper
from omniball_driver.drive.units import DriveUnits

UNITS = DriveUnits(encoder_increments_per_rev=4096, gear_ratio=4.0, rated_torque=0.12)
FINITE = st.floats(allow_nan=False, allow_infinity=False)


@given(FINITE, FINITE)
def test_target_velocity_succeeds_within_int32_and_monotonic(a, b):
    low, high = sorted((a, b))
    assert -2 ** 31 <= UNITS.target_velocity(low) <= UNITS.target_velocity(high) <= 2 ** 31 - 1


@given(FINITE)
def test_torque_offset_succeeds_within_its_bound(torque):
    assert -2000 <= UNITS.torque_offset(torque) <= 2000


@given(st.integers(-2 ** 31, 2 ** 31 - 1),
       st.lists(st.integers(-2 ** 31 + 1, 2 ** 31 - 1), max_size=50))
def test_unwrapper_succeeds_recovering_the_true_motion(start, moves):
    # The drive's counter is the true position modulo 2³², as a signed int32.
    unwrap = PositionUnwrapper()
    true_position = start
    unwrap.update(start)
    for move in moves:
        true_position += move
        raw = (true_position + 2 ** 31) % 2 ** 32 - 2 ** 31
        assert unwrap.update(raw) == true_position


FRAMES = st.builds(
    lambda can_id, data, remote, extended: can.Message(
        arbitration_id=can_id if extended else can_id & 0x7FF, data=b'' if remote else data,
        dlc=len(data), is_remote_frame=remote, is_extended_id=extended),
    st.integers(0, 0x1FFFFFFF), st.binary(max_size=8), st.booleans(), st.booleans())


@given(FRAMES)
def test_frame_check_succeeds_for_any_frame(msg):
    rejection = FrameCheck((1, 2)).rejection(msg)
    assert rejection is None or rejection.detail


@settings(max_examples=8)   # no deadline, no too_slow check: the profile of conftest.py
@given(st.lists(FRAMES, min_size=1, max_size=60))
def test_controller_succeeds_surviving_random_frames_with_finite_feedback(frames):
    rig = Rig('random-frames')
    rig.start()
    try:
        rig.enable()
        rig.run((3.0, -3.0))
        rig.robot.send_frames(frames)
        seen = len(rig.feedback)
        # Whatever the frames did (a stop is fine), the loop goes on and the feedback it
        # delivers stays finite.
        rig.wait(lambda: len(rig.feedback) > seen + 10, 'ten more SYNC cycles')
        for feedback in rig.feedback:
            for joint in feedback.joints:
                if joint is not None:
                    assert all(math.isfinite(v)
                               for v in (joint.position, joint.velocity, joint.effort))
        status = rig.controller.status()
        assert all(math.isfinite(d.velocity_command) for d in status.drives)
    finally:
        rig.close()
