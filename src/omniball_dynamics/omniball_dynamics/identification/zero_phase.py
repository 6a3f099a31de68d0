"""Zero-phase low-pass filtering and differentiation of uniformly sampled signals.

The accelerations of the fit must not lag the torques they explain: a causal filter's
delay of a few milliseconds is a phase error that grows with frequency and biases the
inertia. The filter here is the Butterworth low-pass (``order`` poles, bilinear transform
with pre-warped cut-off) applied forward and then backward, as scipy's ``filtfilt`` does:
its phase cancels, its magnitude is the Butterworth's squared,

    |H(f)|² = 1 / (1 + (tan(π f / f_s) / tan(π f_c / f_s))^(2·order)),

i.e. −6 dB at the cut-off f_c. It is applied as that gain in the frequency domain, which is
the same filter without a Python loop over samples. The signal is extended at both ends by
its odd reflection (filtfilt's ``padtype='odd'``) so that the circular transform sees no
step where the segment ends; samples near the ends are still less trustworthy, and the
caller trims them (:func:`settling_time`).
"""

from __future__ import annotations

import math

import numpy as np

DEFAULT_CUTOFF = 8.0
DEFAULT_ORDER = 2


def _gain(count: int, sample_rate: float, cutoff: float, order: int) -> np.ndarray:
    """|H|² of the forward-backward Butterworth at the rfft frequencies of ``count``."""
    frequencies = np.fft.rfftfreq(count, d=1.0 / sample_rate)
    warped = np.tan(np.pi * np.minimum(frequencies / sample_rate, 0.5 - 1e-12))
    ratio = warped / math.tan(math.pi * cutoff / sample_rate)
    return 1.0 / (1.0 + ratio ** (2 * order))


def low_pass(signal: np.ndarray, sample_rate: float, cutoff: float = DEFAULT_CUTOFF,
             order: int = DEFAULT_ORDER) -> np.ndarray:
    """Zero-phase Butterworth low-pass of ``signal`` along axis 0.

    :param signal: (N,) or (N, k) samples at a uniform rate.
    :param sample_rate: f_s [Hz].
    :param cutoff: f_c [Hz], below the Nyquist frequency f_s / 2.
    :param order: poles of the Butterworth applied each way.
    :raises ValueError: for a cut-off at or above Nyquist, or an order below 1.
    """
    if not 0.0 < cutoff < sample_rate / 2.0:
        raise ValueError(f'the cut-off {cutoff} Hz must lie between 0 and the Nyquist '
                         f'frequency {sample_rate / 2.0:g} Hz')
    if order < 1:
        raise ValueError(f'the filter order must be at least 1, got {order}')
    x = np.asarray(signal, dtype=float)
    count = x.shape[0]
    pad = min(count - 1, int(math.ceil(settling_time(cutoff) * sample_rate)))
    if pad > 0:
        head = 2.0 * x[0] - x[pad:0:-1]
        tail = 2.0 * x[-1] - x[-2:-pad - 2:-1]
        x = np.concatenate((head, x, tail))
    spectrum = np.fft.rfft(x, axis=0)
    gain = _gain(x.shape[0], sample_rate, cutoff, order)
    if x.ndim > 1:
        gain = gain[:, None]
    filtered = np.fft.irfft(spectrum * gain, n=x.shape[0], axis=0)
    return filtered[pad:pad + count]


def derivative(signal: np.ndarray, sample_rate: float) -> np.ndarray:
    """d/dt along axis 0 by central differences (one-sided at the ends): no time shift."""
    return np.gradient(np.asarray(signal, dtype=float), 1.0 / sample_rate, axis=0)


def settling_time(cutoff: float) -> float:
    """[s] after which the filter's response to a segment's end has died out.

    A second-order Butterworth's impulse response decays as exp(−2π f_c t / √2); two
    periods of the cut-off leave exp(−4π / √2) ≈ 1e-4 of it.
    """
    return 2.0 / cutoff
