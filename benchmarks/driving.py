"""Driving the reference path through cmd_vel, as the demo does."""

from __future__ import annotations

import time

from omniball_kinematics.reference_path import (PAPER_FIG8_PATH, Segment, command_at, duration,
                                                path_length, scaled)

from benchmarks.ros_probe import Probe

#: Twist rate of the demo (``omniball_driver.ros.demo``): a planner's typical rate.
COMMAND_RATE = 20.0


def path_of_length(length: float) -> tuple[Segment, ...]:
    """Return the demo's multi-segment path stretched to ``length``.

    The path's segments: forward, left, back, diagonal.
    """
    return scaled(PAPER_FIG8_PATH, length)


def path_lasting(seconds: float) -> tuple[Segment, ...]:
    """Return the same path, stretched to take ``seconds`` at its speeds."""
    return path_of_length(seconds * path_length(PAPER_FIG8_PATH) / duration(PAPER_FIG8_PATH))


def drive(probe: Probe, segments: tuple[Segment, ...]) -> float:
    """Publish the path's velocity at COMMAND_RATE until it ends, then zero.

    Returns the wall-clock time of the first Twist [s]. Ticks follow a fixed schedule, so a late
    one does not shift the rest.
    """
    start = time.monotonic()
    wall_start = time.time()
    total = duration(segments)
    tick = 0
    while True:
        due = start + tick / COMMAND_RATE
        time.sleep(max(0.0, due - time.monotonic()))
        t = time.monotonic() - start
        if t >= total:
            break
        probe.send(*command_at(segments, t))
        tick += 1
    probe.send(0.0, 0.0)
    return wall_start
