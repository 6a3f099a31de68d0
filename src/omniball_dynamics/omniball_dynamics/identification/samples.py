"""Measured joint samples → clean, evenly sampled segments with zero-phase accelerations.

What reaches the fit is only what survives, in this order (each drop is counted):

1. a sample with a non-finite velocity or effort is dropped (the fit needs no position);
2. a sample whose stamp equals the last kept one is a duplicate, one before it is out of
   order: both are dropped (a stream is not re-sorted: a stamp that goes back means a
   clock or a publisher that cannot be trusted for that sample);
3. a step between the kept stamps longer than ``max_gap`` splits the run into segments
   (a dropped sample within a segment is bridged by the resampling below);
4. each segment is resampled onto a uniform grid at the run's median period (linear
   interpolation; stamp jitter would otherwise become derivative noise) and kept with its
   filter: a zero-phase low-pass (:mod:`.zero_phase`) and a trim by the filter's settling
   time at both ends; a segment too short for that is dropped.

The fit filters both sides of τ = Y θ with that one filter: the measured torques and every
column of Y, each column computed from the unfiltered speeds first (ẇ is the derivative
of w, so its filtered column is the derivative of the filtered speeds). The filter is
linear, so the model holds between the filtered signals exactly, the nonlinear columns
(σ(w), the rolling direction) included, while the torque the drives' velocity loops add
above the cut-off (their answer to each setpoint step, which no 100 Hz sample of ẇ
resolves) is taken out of both.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from omniball_dynamics.identification import zero_phase
from omniball_dynamics.identification.errors import IdentificationError

#: A segment shorter than this after trimming [s] is dropped: too little for the filter.
MIN_SEGMENT_DURATION = 1.0
#: A step between stamps beyond this many median periods is a gap, unless told otherwise.
GAP_PERIODS = 5.0


@dataclass(frozen=True)
class JointSamples:
    """Samples of both rollers as read.

    Stamp [ns], position [rad], velocity [rad/s], effort [N·m]; arrays of shape (N,) and
    (N, 2).
    """

    stamps_ns: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    efforts: np.ndarray


@dataclass(frozen=True)
class Segment:
    """One run on a uniform grid, with its filter.

    :ivar time: [s from the first kept sample] of the trimmed grid.
    :ivar speeds: filtered w [rad/s]; accelerations: its derivative ẇ [rad/s²];
        torques: filtered τ [N·m]: all trimmed, of shape (len(time), 2).
    :ivar raw_speeds: w on the whole grid, unfiltered, for columns that :meth:`filtered`
        then filters alike.
    """

    time: np.ndarray
    speeds: np.ndarray
    accelerations: np.ndarray
    torques: np.ndarray
    raw_speeds: np.ndarray
    sample_rate: float
    cutoff: float
    order: int
    inner: np.ndarray

    def filtered(self, values: np.ndarray) -> np.ndarray:
        """``values`` on the whole grid (axis 0), filtered and trimmed as the torques."""
        return zero_phase.low_pass(values, self.sample_rate, self.cutoff, self.order)[self.inner]

    def derivative(self, values: np.ndarray) -> np.ndarray:
        """d/dt of ``values`` on the whole grid, unfiltered."""
        return zero_phase.derivative(values, self.sample_rate)


@dataclass(frozen=True)
class Prepared:
    """The segments, the grid's rate [Hz] and what was dropped (name → count)."""

    segments: list[Segment]
    sample_rate: float
    dropped: Counter = field(default_factory=Counter)

    @property
    def sample_count(self) -> int:
        return sum(len(s.time) for s in self.segments)


def prepare(samples: JointSamples, cutoff: float = zero_phase.DEFAULT_CUTOFF,
            order: int = zero_phase.DEFAULT_ORDER, max_gap: float | None = None) -> Prepared:
    """Clean, split, resample, filter and differentiate (see the module docstring).

    :param cutoff: low-pass cut-off [Hz] of the filter.
    :param order: Butterworth order applied each way.
    :param max_gap: [s]; None: :data:`GAP_PERIODS` median periods.
    :raises IdentificationError: when nothing usable is left, saying why.
    """
    dropped: Counter = Counter()
    stamps = np.asarray(samples.stamps_ns, dtype=np.int64)
    values = np.concatenate((samples.velocities, samples.efforts), axis=1)
    finite = np.all(np.isfinite(values), axis=1)
    dropped['non-finite'] = int(np.count_nonzero(~finite))
    # Each kept sample must be later than the last kept one: a running maximum of the
    # finite samples' stamps shows both duplicates and stamps that went back.
    finite_stamps = np.where(finite, stamps, np.iinfo(np.int64).min)
    previous = np.concatenate(([np.iinfo(np.int64).min],
                               np.maximum.accumulate(finite_stamps)[:-1]))
    duplicate = finite & (stamps == previous)
    backwards = finite & (stamps < previous)
    dropped['duplicate'] = int(np.count_nonzero(duplicate))
    dropped['out of order'] = int(np.count_nonzero(backwards))
    keep = finite & ~duplicate & ~backwards
    if np.count_nonzero(keep) < 3:
        raise IdentificationError(
            f'only {int(np.count_nonzero(keep))} usable joint samples out of {len(stamps)} '
            f'(non-finite {dropped["non-finite"]}, duplicate {dropped["duplicate"]}, '
            f'out of order {dropped["out of order"]})')
    index = np.flatnonzero(keep)
    times = (stamps[index] - stamps[index[0]]) * 1e-9
    steps = np.diff(times)
    period = float(np.median(steps))
    gap = GAP_PERIODS * period if max_gap is None else max_gap
    breaks = steps > gap
    dropped['gaps split'] = int(np.count_nonzero(breaks))
    sample_rate = 1.0 / period
    if not cutoff < sample_rate / 2.0:
        raise IdentificationError(
            f'the cut-off {cutoff} Hz is not below the Nyquist frequency '
            f'{sample_rate / 2.0:.1f} Hz of this bag (median period {period * 1e3:.2f} ms): '
            f'give a lower --cutoff')
    trim = zero_phase.settling_time(cutoff)
    segments: list[Segment] = []
    starts = np.concatenate(([0], np.flatnonzero(breaks) + 1))
    ends = np.concatenate((starts[1:], [len(index)]))
    for start, end in zip(starts, ends):
        t = times[start:end]
        if t[-1] - t[0] - 2.0 * trim < MIN_SEGMENT_DURATION:
            dropped['samples in short segments'] += int(end - start)
            continue
        segments.append(_filtered(t, samples, index[start:end], sample_rate, cutoff, order,
                                  trim))
    if not segments:
        raise IdentificationError(
            f'no run of samples without a gap lasts {MIN_SEGMENT_DURATION + 2 * trim:.1f} s '
            f'(a gap: a step over {gap * 1e3:.0f} ms); '
            f'{len(index)} samples in {len(starts)} pieces')
    return Prepared(segments, sample_rate, dropped)


def _filtered(t: np.ndarray, samples: JointSamples, rows: np.ndarray, sample_rate: float,
              cutoff: float, order: int, trim: float) -> Segment:
    count = int(math.floor((t[-1] - t[0]) * sample_rate)) + 1
    grid = t[0] + np.arange(count) / sample_rate
    raw = np.concatenate((samples.velocities[rows], samples.efforts[rows]), axis=1)
    uniform = np.column_stack([np.interp(grid, t, raw[:, k]) for k in range(raw.shape[1])])
    smooth = zero_phase.low_pass(uniform, sample_rate, cutoff, order)
    accelerations = zero_phase.derivative(smooth[:, :2], sample_rate)
    inner = (grid >= grid[0] + trim) & (grid <= grid[-1] - trim)
    return Segment(grid[inner], smooth[inner, :2], accelerations[inner], smooth[inner, 2:],
                   uniform[:, :2], sample_rate, cutoff, order, inner)
