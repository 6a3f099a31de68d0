"""The position counter on its own: 0x6064 from the shaft angle, floor, preset, int32 wrap."""

from __future__ import annotations

import math

from omniball_sim.firmware.position_counter import PositionCounter, wrap_int32

#: 4096 increments per revolution, the shipped drives' encoder.
INCREMENTS_PER_RADIAN = 4096 / (2.0 * math.pi)


def angle_of(increments: float) -> float:
    """Return the shaft angle [rad] of ``increments`` encoder increments."""
    return increments / INCREMENTS_PER_RADIAN


def test_wrap_int32_succeeds_at_both_ends():
    assert wrap_int32(2 ** 31 - 1) == 2 ** 31 - 1
    assert wrap_int32(2 ** 31) == -2 ** 31                # one past the top: the bottom
    assert wrap_int32(-2 ** 31 - 1) == 2 ** 31 - 1        # one below the bottom: the top
    assert wrap_int32(2 ** 32 + 5) == 5                   # a whole turn of the counter


def test_read_succeeds_counting_whole_increments_only():
    counter = PositionCounter(INCREMENTS_PER_RADIAN)
    assert counter.read(0.0) == 0
    # Half an increment margin either way: the angle is a float, the count is its floor.
    assert counter.read(angle_of(4096.5)) == 4096          # one revolution
    assert counter.read(angle_of(0.5)) == 0                # half an increment: not yet one
    assert counter.read(angle_of(-0.5)) == -1              # floor, not truncation


def test_preset_succeeds_reading_the_value_then_counting_on():
    counter = PositionCounter(INCREMENTS_PER_RADIAN)
    here = angle_of(100.5)                                 # 100 increments counted
    counter.preset(here, -7)
    assert counter.read(here) == -7
    # 10 increments further: -7 + 10 = 3.
    assert counter.read(angle_of(110.5)) == 3


def test_read_succeeds_wrapping_past_the_int32_top():
    counter = PositionCounter(INCREMENTS_PER_RADIAN)
    start = angle_of(0.5)                                  # 0 increments counted
    counter.preset(start, 2 ** 31 - 1000)
    # Advanced by 1000 increments: 2**31 - 1000 + 1000 = 2**31, which wraps to -2**31.
    assert counter.read(angle_of(1000.5)) == -2 ** 31
    assert counter.read(angle_of(999.5)) == 2 ** 31 - 1    # one before: the top
    # Half an increment below the preset point counts one less: 2**31 - 1001.
    assert counter.read(angle_of(-0.5)) == 2 ** 31 - 1001
