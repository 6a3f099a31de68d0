"""0x60C2's two sub-indices and the period they name (CiA 402: value × 10^index s)."""

from __future__ import annotations

import pytest

from omniball_common.cia402 import interpolation_period_digits, interpolation_period_from


@pytest.mark.parametrize('period, expected', [
    (0.01, (100, -4)),         # 100 Hz: 1000 × 10^-5 would not fit
    (0.005, (50, -4)),         # 200 Hz
    (1.0 / 300.0, (33, -4)),   # 300 Hz: 3.3 ms, the finest that fits UNSIGNED8
    (0.001, (100, -5)),        # 1 kHz
])
def test_interpolation_period_succeeds_in_the_finest_digits_that_fit(period, expected):
    assert interpolation_period_digits(period) == expected
    # Within half a digit: 0.5 / 33 = 1.5 % at 300 Hz, the coarsest here.
    digits, power = expected
    assert interpolation_period_from(digits, power) == pytest.approx(period, rel=0.5 / digits)


def test_interpolation_period_fails_beyond_what_0x60c2_holds():
    with pytest.raises(ValueError, match='does not fit 0x60C2'):
        interpolation_period_digits(300.0)
