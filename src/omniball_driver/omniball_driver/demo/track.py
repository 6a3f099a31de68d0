"""What the demo records while it drives a reference path, and what it reports after.

It records, and reports after, the commanded path, odometry and (on the simulator) ground
truth, compared point by point.

Odometry and ground truth are compared at their header stamps (the time of the
measurement), not at their arrival, so queueing between the nodes does not count as error.

Slip is what the robot measured: dynamics_node's traction status (``slipping``, from its
IMU and rollers, once a second in /diagnostics), not the simulator's truth, so the plot
shows what a robot without ground truth knows. A span runs from a status saying
``true`` to the next one saying otherwise, so its ends are known to within a second.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from omniball_kinematics.reference_path import Segment, commanded_positions, path_length


@dataclass
class DemoTrack:
    """Samples (t, x, y) taken during one run, t in seconds from the start of the path."""

    segments: tuple[Segment, ...]
    odometry: list[tuple[float, float, float]] = field(default_factory=list)
    ground_truth: list[tuple[float, float, float]] = field(default_factory=list)
    #: (t, slipping) of each traction status of dynamics_node.
    slip_status: list[tuple[float, bool]] = field(default_factory=list)

    def commanded(self) -> np.ndarray:
        """Return the ideal path (t, x, y): the commanded velocities integrated exactly."""
        times, positions = commanded_positions(self.segments, rate=100.0)
        return np.column_stack((times, positions))

    def paired_error(self) -> np.ndarray:
        """Return the distance [m] between odometry and ground truth at each odometry sample.

        Ground truth is interpolated to the odometry times; the result is empty without ground
        truth.
        """
        if len(self.ground_truth) < 2 or not self.odometry:
            return np.zeros(0)
        truth = np.array(self.ground_truth)
        odom = np.array(self.odometry)
        inside = (odom[:, 0] >= truth[0, 0]) & (odom[:, 0] <= truth[-1, 0])
        odom = odom[inside]
        x = np.interp(odom[:, 0], truth[:, 0], truth[:, 1])
        y = np.interp(odom[:, 0], truth[:, 0], truth[:, 2])
        return np.hypot(odom[:, 1] - x, odom[:, 2] - y)

    def slip_spans(self) -> list[tuple[float, float]]:
        """Return (start, end) [s] of each stretch the traction status said ``slipping``.

        One still open at the last status ends there.
        """
        spans: list[tuple[float, float]] = []
        start: float | None = None
        for t, slipping in self.slip_status:
            if slipping and start is None:
                start = t
            elif not slipping and start is not None:
                spans.append((start, t))
                start = None
        if start is not None:
            spans.append((start, self.slip_status[-1][0]))
        return spans

    def summary(self) -> dict[str, float | None]:
        errors = self.paired_error()
        length = path_length(self.segments)
        final_command = tuple(self.commanded()[-1, 1:])
        final_odom = self.odometry[-1][1:] if self.odometry else (math.nan, math.nan)
        return {
            'path_length': length,
            'final_odometry_to_command': math.dist(final_odom, final_command),
            'max_odometry_error': float(errors.max()) if errors.size else None,
            'final_odometry_error': float(errors[-1]) if errors.size else None,
            'max_error_percent_of_path': (100.0 * float(errors.max()) / length
                                          if errors.size else None),
            'slip_spans': len(self.slip_spans()),
        }

    def plot(self, path: Path) -> None:
        """PNG of commanded path, odometry and ground truth in the odom frame."""
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt

        figure, axes = plt.subplots(figsize=(7, 6))
        for samples, style, label in ((self.commanded(), 'k-', 'commanded'),
                                      (self.ground_truth, 'g-', 'ground truth (simulator)'),
                                      (self.odometry, 'b--', 'odometry (/odom)')):
            if len(samples):
                data = np.asarray(samples)
                axes.plot(data[:, 1], data[:, 2], style, label=label,
                          linewidth=3 if style == 'k-' else 1.5,
                          alpha=0.35 if style == 'k-' else 1.0)
        self._plot_slip(axes)
        axes.set(xlabel='x [m] (odom)', ylabel='y [m] (odom)',
                 title='omniball demo: commanded path, odometry and ground truth')
        axes.axis('equal')
        axes.grid(True)
        axes.legend()
        figure.tight_layout()
        path.parent.mkdir(parents=True, exist_ok=True)
        figure.savefig(path, dpi=120)
        plt.close(figure)

    def _plot_slip(self, axes) -> None:
        """Where the robot was (ground truth, else odometry) while slip was reported."""
        track = np.asarray(self.ground_truth if self.ground_truth else self.odometry)
        if not len(track):
            return
        for index, (start, end) in enumerate(self.slip_spans()):
            inside = track[(track[:, 0] >= start) & (track[:, 0] <= end)]
            if not len(inside):
                continue
            label = 'slip reported (dynamics_node)' if index == 0 else None
            axes.plot(inside[:, 1], inside[:, 2], 'r-', linewidth=6, alpha=0.5, label=label)
            axes.plot(*inside[0, 1:], 'rx', markersize=10)
