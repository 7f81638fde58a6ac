"""Spectral building blocks against closed forms."""

import numpy as np
from scipy import integrate
from scipy.special import gamma

from tomoscope.fourier.spectrum import VK_CONSTANT, piston_filter, sh_response2, von_karman_unit_psd


def test_von_karman_constant_closed_form():
    expected = (24 * gamma(6 / 5) / 5) ** (5 / 6) * gamma(11 / 6) ** 2 / (2 * np.pi ** (11 / 3))
    assert np.isclose(VK_CONSTANT, expected, rtol=1e-14)
    assert abs(VK_CONSTANT - 0.023) < 2e-4


def test_kolmogorov_phase_variance_outside_a_disk():
    """∫_{|f|>fc} 0.0229 r0^(-5/3) f^(-11/3) d²f = 0.0229·2π·(3/5) r0^(-5/3) fc^(-5/3)."""
    lam, r0, fc = 500e-9, 0.157, 1.0
    k = 2 * np.pi / lam
    j = r0 ** (-5 / 3) / (0.423 * k**2)
    psd = lambda f: j * von_karman_unit_psd(f**2, lam, 1e12) * 2 * np.pi * f  # noqa: E731
    num, _ = integrate.quad(psd, fc, np.inf, limit=200)
    closed = VK_CONSTANT * 2 * np.pi * (3 / 5) * r0 ** (-5 / 3) * fc ** (-5 / 3)
    assert np.isclose(num, closed, rtol=1e-6)


def test_piston_filter_limits_and_series():
    d = 39.3
    f = np.array([0.0, 1e-6, 1e-5, 1e-4, 1e-2, 1.0, 10.0])
    p = piston_filter(f, d)
    assert p[0] == 0.0
    x = np.pi * d * f[1:4]
    assert np.allclose(p[1:4], x**2 / 4, rtol=1e-3)
    assert np.all(np.diff(p[:6]) > 0)
    assert abs(p[-1] - 1) < 1e-3 and np.all(p <= 1)
    # continuity across the series/closed-form switch at π D f = 1e-3
    f0 = 1e-3 / (np.pi * d)
    assert np.isclose(
        piston_filter(np.array([f0 * 0.999999]), d)[0],
        piston_filter(np.array([f0 * 1.000001]), d)[0],
        rtol=1e-5,
    )


def test_sh_response_is_gradient_times_subaperture_average():
    fx, fy, d = 0.3, -0.7, 0.5
    m2 = sh_response2(fx, fy, d)
    assert np.isclose(
        m2, 4 * np.pi**2 * (fx**2 + fy**2) * np.sinc(d * fx) ** 2 * np.sinc(d * fy) ** 2
    )
    assert sh_response2(0.0, 0.0, d) == 0.0
