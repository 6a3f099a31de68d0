"""The fit's picture: measured and predicted torque, residuals, the excitation's spectrum."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from omniball_dynamics.identification.fit import HELD_OUT_SHARE, Identification, stacked
from omniball_dynamics.identification.samples import Prepared
from omniball_dynamics.platform_model import PlatformModel

PICTURE_NAME = 'identification.png'


def write_report(directory: str | Path, prepared: Prepared, result: Identification,
                 configured: PlatformModel) -> Path:
    """``directory``/identification.png; returns its path."""
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot

    regressor = result.regressor
    times, rows, torques = stacked(regressor, prepared)
    time = times[::2].copy()
    y = rows.reshape(len(time), 2, -1)
    measured = torques.reshape(len(time), 2).copy()
    identified = y @ result.theta
    predicted = y @ regressor.parameters_of(configured)
    split = time[0] + (1.0 - HELD_OUT_SHARE) * (time[-1] - time[0])
    # No line across a gap between segments.
    gaps = np.flatnonzero(np.diff(time) > 1.5 / prepared.sample_rate) + 1
    time, measured, identified, predicted = (np.insert(a.astype(float), gaps, np.nan, axis=0)
                                             for a in (time, measured, identified, predicted))

    figure, axes = pyplot.subplots(4, 1, figsize=(11, 12))
    for roller, axis in enumerate(axes[:2]):
        axis.plot(time, measured[:, roller], lw=0.8, color='black', label='measured')
        axis.plot(time, predicted[:, roller], lw=0.8, color='tab:red', label='configured model')
        axis.plot(time, identified[:, roller], lw=0.8, color='tab:blue', ls='--',
                  label='identified model')
        axis.axvline(split, color='grey', ls=':', label='held out from here')
        axis.set_ylabel(f'roller {roller + 1} torque [N·m]')
        axis.legend(loc='upper right', fontsize=8)
    axes[0].set_title('Torque at the rollers: measured and predicted from the measured motion '
                      '(both filtered alike)')
    residual = axes[2]
    for label, values, colour in (('configured', predicted, 'tab:red'),
                                  ('identified', identified, 'tab:blue')):
        error = measured - values
        rms = float(np.sqrt(np.nanmean(error ** 2)))
        residual.plot(time, error[:, 0], lw=0.6, color=colour,
                      label=f'{label}: roller 1 (RMS both {rms:.3g} N·m)')
    residual.axvline(split, color='grey', ls=':')
    residual.set_ylabel('measured − predicted [N·m]')
    residual.set_xlabel('time [s]')
    residual.legend(loc='upper right', fontsize=8)
    spectrum = axes[3]
    longest = max(prepared.segments, key=lambda s: len(s.time))
    frequencies = np.fft.rfftfreq(len(longest.time), d=1.0 / prepared.sample_rate)
    for roller in range(2):
        amplitude = np.abs(np.fft.rfft(longest.speeds[:, roller])) * 2 / len(longest.time)
        spectrum.semilogy(frequencies[1:], amplitude[1:], lw=0.8, label=f'roller {roller + 1}')
    spectrum.set_xlim(0.0, min(5.0, prepared.sample_rate / 2))
    spectrum.set_xlabel('frequency [Hz]')
    spectrum.set_ylabel('roller speed amplitude [rad/s]')
    spectrum.set_title('Excitation: spectrum of the measured roller speeds')
    spectrum.legend(fontsize=8)
    figure.tight_layout()
    target = Path(directory)
    target.mkdir(parents=True, exist_ok=True)
    path = target / PICTURE_NAME
    figure.savefig(path, dpi=100)
    pyplot.close(figure)
    return path
