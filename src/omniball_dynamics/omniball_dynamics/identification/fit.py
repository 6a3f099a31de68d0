"""Least-squares fit of τ = Y θ on prepared segments.

Also its statistics, a held-out check, and the parameter values that reproduce the
identified products (:mod:`.regressor`).

Statistics: θ̂ = argmin ‖Y θ − τ‖ (columns scaled to unit norm first, which is also the
matrix whose condition number is reported); residual variance s² = ‖r‖² / (n − p); the
standard error of θ̂_k is s √((YᵀY)⁻¹_kk) and the 95 % interval θ̂_k ± 1.96 of it (normal
approximation: n − p is in the thousands). The filtered residuals are correlated over about
f_s / (2 f_c) samples, not independent as the formula assumes, so these errors are a lower
bound: the tests' tolerances are several of them.

Validation: the fit uses the first three quarters of the run's time; the last quarter is
held out, and both the configured and the identified model predict its torques.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from omniball_dynamics.identification.errors import IdentificationError
from omniball_dynamics.identification.regressor import (QUANTITIES, ExcitationCheck,
                                                        Regressor, check_excitation)
from omniball_dynamics.identification.samples import Prepared
from omniball_dynamics.platform_model import (GRAVITY, PLATFORM_PARAMETERS, PlatformModel,
                                              PlatformParameters, reason_invalid)

Z_95 = 1.959963984540054
#: Share of the run's time held out for validation, at its end.
HELD_OUT_SHARE = 0.25
#: The rollers must turn faster than this [rad/s] at some point for a run to count as
#: motion: 0.5 rad/s is 12.5 mm/s at a 25 mm roller's rim.
MIN_PEAK_SPEED = 0.5
_RANGES = {spec.name: (spec.minimum, spec.maximum) for spec in PLATFORM_PARAMETERS}


@dataclass(frozen=True)
class Estimate:
    """One identified quantity: value, standard error and 95 % interval, in its unit."""

    name: str
    value: float
    standard_error: float

    @property
    def interval(self) -> tuple[float, float]:
        half = Z_95 * self.standard_error
        return self.value - half, self.value + half


@dataclass(frozen=True)
class Identification:
    """The fit and its checks.

    :ivar estimates: the identified quantities in column order.
    :ivar condition_number: of Y with unit-norm columns.
    :ivar residual_rms: RMS of τ − Y θ̂ on the fitted rows [N·m].
    :ivar held_out_rms: torque prediction RMS on the held-out quarter [N·m], by model
        ('configured', 'identified').
    :ivar excitation: the run's column energies and independence.
    :ivar fit_rows: rows (roller samples) fitted; held_out_rows: rows validated.
    """

    regressor: Regressor
    estimates: tuple[Estimate, ...]
    condition_number: float
    residual_rms: float
    held_out_rms: dict[str, float]
    excitation: ExcitationCheck
    fit_rows: int
    held_out_rows: int

    @property
    def theta(self) -> np.ndarray:
        return np.array([e.value for e in self.estimates])

    def estimate(self, name: str) -> Estimate:
        return next(e for e in self.estimates if e.name == name)


def stacked(regressor: Regressor, prepared: Prepared
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (time [s] per row, Y rows (2N, p), τ rows (2N,)) of all segments.

    Roller by roller; Y's columns filtered as the torques (:mod:`.samples`).
    """
    times, rows, torques = [], [], []
    width = len(regressor.names)
    for segment in prepared.segments:
        raw = regressor.columns(segment.raw_speeds, segment.derivative(segment.raw_speeds))
        y = segment.filtered(raw.reshape(len(raw), 2 * width))
        times.append(np.repeat(segment.time, 2))
        rows.append(y.reshape(-1, width))
        torques.append(segment.torques.reshape(-1))
    return np.concatenate(times), np.concatenate(rows), np.concatenate(torques)


def identify(prepared: Prepared, configured: PlatformModel) -> Identification:
    """Fit the identifiable quantities; check the run excites each one.

    :param configured: the model the user runs today (its geometry is the regressor's).
    :raises IdentificationError: the robot never moved, or a quantity is not excited
        (every such quantity is named, with the motion that would excite it).
    """
    peak = max(float(np.max(np.abs(s.speeds))) for s in prepared.segments)
    if peak < MIN_PEAK_SPEED:
        raise IdentificationError(
            f'the robot never moved: the fastest roller speed is {peak:.3g} rad/s (needs '
            f'{MIN_PEAK_SPEED} rad/s); record while driving, e.g. with `identify excite`')
    regressor = Regressor(configured.kinematics)
    times, rows, torques = stacked(regressor, prepared)
    split = times[0] + (1.0 - HELD_OUT_SHARE) * (times[-1] - times[0])
    fitted = times < split
    y_fit, tau_fit = rows[fitted], torques[fitted]
    run = check_excitation(regressor.names, y_fit)
    shortfalls = run.shortfalls()
    if shortfalls:
        raise IdentificationError('too little excitation to identify:\n  ' +
                                  '\n  '.join(shortfalls))
    count, width = y_fit.shape
    scale = np.sqrt(np.einsum('ij,ij->j', y_fit, y_fit))
    scaled = y_fit / scale
    solution, *_ = np.linalg.lstsq(scaled, tau_fit, rcond=None)
    theta = solution / scale
    residual = tau_fit - y_fit @ theta
    variance = float(residual @ residual) / (count - width)
    singular = np.linalg.svd(scaled, compute_uv=False)
    covariance = variance * np.linalg.inv(scaled.T @ scaled) / np.outer(scale, scale)
    estimates = tuple(Estimate(name, float(value), math.sqrt(max(float(var), 0.0)))
                      for name, value, var in zip(regressor.names, theta,
                                                  np.diag(covariance)))
    held_y, held_tau = rows[~fitted], torques[~fitted]
    held_out = {}
    for label, parameters in (('configured', regressor.parameters_of(configured)),
                              ('identified', theta)):
        error = held_tau - held_y @ parameters
        held_out[label] = float(np.sqrt(np.mean(error ** 2))) if len(error) else math.nan
    return Identification(regressor, estimates, float(singular[0] / singular[-1]),
                          float(np.sqrt(np.mean(residual ** 2))), held_out, run, count,
                          int(np.count_nonzero(~fitted)))


@dataclass(frozen=True)
class Split:
    """Parameter values that reproduce the identified products.

    :ivar parameters: the configured ones with the identified values put in.
    :ivar mass_source: 'weighed' (from --mass) or 'configured'.
    :ivar derived: name → how the value was made from the estimates, for the output.
    """

    parameters: PlatformParameters
    mass_source: str
    derived: dict[str, str]


def split(result: Identification, configured: PlatformParameters,
          mass: float | None) -> Split:
    """Masses, inertias, C_rr and friction from the estimates.

    The total mass is ``mass`` (the difference goes to ``mass_platform``, the wheels keep
    their configured masses) or the configured one. Where H_ii is the only inertia
    (α = π/4), I_M stays configured and I_W = H_ii − (M + I_M/r²) R²; where the effective
    mass is identified too, I_W = H_ii − M_eff R² and I_M = (M_eff − M) r².
    C_rr = (C_rr M g) / (M g). A friction value whose interval reaches below 0 but whose
    value is not significantly negative is written as 0. Each value is rounded to the digit
    of its standard error's second figure (:func:`significant`), in the output as in the
    file: the data determine no more.

    :raises IdentificationError: when the products cannot come from any valid parameters
        (a mass too large for the identified inertia, significant negative friction).
    """
    p = configured
    wheels = p.mass_active_wheel + p.mass_passive_wheels
    total = p.total_mass if mass is None else mass
    source = 'configured' if mass is None else 'weighed'
    derived: dict[str, str] = {}
    values: dict[str, float] = {'mass_platform': total - wheels}
    errors: dict[str, float] = {}
    if values['mass_platform'] < _RANGES['mass_platform'][0]:
        raise IdentificationError(
            f'--mass {total} kg leaves {total - wheels:.3f} kg for mass_platform once the '
            f'wheels\' {wheels} kg are taken: give the total mass of the whole robot')
    radius = result.regressor.kinematics.roller_radius
    inertia = result.estimate('roller_inertia')
    if result.regressor.combined:
        ball = p.inertia_ball / p.ball_radius ** 2 if p.inertia_form == 'rolling' else 0.0
        effective = total + ball
        values['inertia_roller'] = inertia.value - effective * radius ** 2
        errors['inertia_roller'] = inertia.standard_error
        derived['inertia_roller'] = (
            f'H_ii - (M + I_M/r^2) R^2 with M = {total:g} kg ({source}) and I_M = '
            f'{p.inertia_ball:g} kg*m^2 (configured)')
    else:
        mass_estimate = result.estimate('effective_mass')
        effective = mass_estimate.value
        values['inertia_roller'] = inertia.value - effective * radius ** 2
        values['inertia_ball'] = (effective - total) * p.ball_radius ** 2
        # Their errors added, not in quadrature: H_ii and M_eff are correlated, and this
        # bound is never the smaller.
        errors['inertia_roller'] = inertia.standard_error + \
            mass_estimate.standard_error * radius ** 2
        errors['inertia_ball'] = mass_estimate.standard_error * p.ball_radius ** 2
        derived['inertia_roller'] = 'H_ii - M_eff R^2'
        derived['inertia_ball'] = f'(M_eff - M) r^2 with M = {total:g} kg ({source})'
    if values['inertia_roller'] < _RANGES['inertia_roller'][0]:
        raise IdentificationError(
            f'the identified roller-space inertia H_ii = {inertia.value:.4g} kg*m^2 is less '
            f'than the mass M = {total:g} kg ({source}) alone gives (M_eff R^2 = '
            f'{effective * radius ** 2:.4g}): the mass is too large for these rollers, or '
            f'the torques are not the rollers\' (check gear_ratio and rated_torque)')
    derived['rolling_resistance'] = f'(C_rr M g) / (M g) with M = {total:g} kg ({source})'
    for name, quantity, divisor in (('rolling_resistance', 'rolling_force', total * GRAVITY),
                                    ('roller_viscous_friction', 'viscous_friction', 1.0),
                                    ('roller_coulomb_friction', 'coulomb_friction', 1.0)):
        estimate = result.estimate(quantity)
        values[name] = estimate.value / divisor
        errors[name] = estimate.standard_error / divisor
        if estimate.value < 0.0:
            if estimate.interval[1] < 0.0:
                raise IdentificationError(
                    f'{quantity} is significantly negative ({estimate.value:.3g} ± '
                    f'{estimate.standard_error:.2g}): the torques do not fit a robot that '
                    f'loses energy (a torque sign or the joint order swapped?)')
            values[name] = 0.0
            derived[name] = 'not distinguishable from 0: written as 0'
    for name, error in errors.items():
        values[name] = float(significant(values[name], error))
    parameters = replace(p, **values)
    reason = reason_invalid(parameters)
    if reason:
        raise IdentificationError(f'the identified parameters are not a valid model: {reason}')
    for name, value in values.items():
        low, high = _RANGES[name]
        if (low is not None and value < low) or (high is not None and value > high):
            raise IdentificationError(f'{name} = {value:.4g} is outside its range '
                                      f'[{low}, {high}]')
    return Split(parameters, source, derived)


def significant(value: float, error: float) -> str:
    """Format ``value`` to the digit of the second significant figure of ``error``.

    No digits that the data does not determine.
    """
    if not (math.isfinite(error) and error > 0.0):
        return f'{value:.6g}'
    decimals = max(0, 1 - int(math.floor(math.log10(error))))
    return f'{value:.{decimals}f}'


def table(result: Identification) -> str:
    """Format the identified quantities, statistics and validation as the user reads them."""
    lines = [f'{"quantity":<18} {"value":>12} {"std error":>10} {"95 % interval":>25}  '
             f'unit       meaning']
    for e in result.estimates:
        low, high = e.interval
        interval = f'[{significant(low, e.standard_error)}, ' \
                   f'{significant(high, e.standard_error)}]'
        q = QUANTITIES[e.name]
        lines.append(f'{e.name:<18} {significant(e.value, e.standard_error):>12} '
                     f'{e.standard_error:>10.2g} {interval:>25}  {q.unit:<10} {q.meaning}')
    lines.append(f'condition number (unit-norm columns): {result.condition_number:.1f}')
    lines.append(f'residual RMS: {result.residual_rms:.4g} N*m on {result.fit_rows} roller '
                 f'samples')
    lines.append(f'held-out last quarter ({result.held_out_rows} roller samples), torque '
                 f'prediction RMS: configured {result.held_out_rms["configured"]:.4g} N*m, '
                 f'identified {result.held_out_rms["identified"]:.4g} N*m')
    return '\n'.join(lines)
