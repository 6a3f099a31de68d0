"""Reference paths: piecewise-constant body velocities, heading held.

They are driven by the demo, the end-to-end tests, the benchmarks and the validation report.
The heading is held because the ball drive moves in any direction without turning — the
property the paper's Fig. 8 and Fig. 9 show.

The paper prints no numbers for its Fig. 8 path; :data:`PAPER_FIG8_PATH` is a rectangle
with a diagonal return, which exercises forward, sideways, backward and diagonal motion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Segment:
    """Hold body velocity (vx, vy) [m/s] for ``duration`` seconds."""

    duration: float
    vx: float
    vy: float

    @property
    def length(self) -> float:
        return self.duration * math.hypot(self.vx, self.vy)


#: 2 m forward, 1 m left, 1 m back, 1 m diagonally back-right, a pause between legs.
PAPER_FIG8_PATH: tuple[Segment, ...] = (
    Segment(4.0, 0.5, 0.0),
    Segment(1.0, 0.0, 0.0),
    Segment(2.5, 0.0, 0.4),
    Segment(1.0, 0.0, 0.0),
    Segment(2.5, -0.4, 0.0),
    Segment(1.0, 0.0, 0.0),
    Segment(2.5, -0.4, -0.4),
    Segment(1.0, 0.0, 0.0),
)


def path_length(segments: tuple[Segment, ...]) -> float:
    """Commanded path length [m]."""
    return sum(segment.length for segment in segments)


def scaled(segments: tuple[Segment, ...], length: float) -> tuple[Segment, ...]:
    """Return the same shape and speeds, durations stretched to a total length [m]."""
    factor = length / path_length(segments)
    return tuple(Segment(s.duration * factor, s.vx, s.vy) for s in segments)


def command_at(segments: tuple[Segment, ...], t: float) -> tuple[float, float]:
    """Commanded (vx, vy) at time t [s] after the start; zero after the end."""
    for segment in segments:
        if t < segment.duration:
            return segment.vx, segment.vy
        t -= segment.duration
    return 0.0, 0.0


def duration(segments: tuple[Segment, ...]) -> float:
    return sum(segment.duration for segment in segments)


def commanded_positions(segments: tuple[Segment, ...], rate: float) -> tuple[np.ndarray,
                                                                             np.ndarray]:
    """Return the times [s] and (x, y) [m] of the ideal path.

    Piecewise-constant velocity integrated exactly (heading 0, so body and odom axes coincide).
    """
    times = np.arange(0.0, duration(segments) + 0.5 / rate, 1.0 / rate)
    velocities = np.array([command_at(segments, t) for t in times])
    positions = np.zeros((len(times), 2))
    positions[1:] = np.cumsum(velocities[:-1] * np.diff(times)[:, None], axis=0)
    return times, positions
