"""Exact limits of the MMSE model (docs/design.md#exact-limits), fast engine and general path."""

import numpy as np
import pytest
from scipy import integrate

from tomoscope.atmosphere.reference import reference_profile
from tomoscope.fourier import SystemConfig, SystemConfigError, tomographic_error
from tomoscope.fourier.reference import residual_psd
from tomoscope.fourier.spectrum import piston_filter, von_karman_unit_psd

J0 = 3.3e-13
NO_NOISE = SystemConfig(noise_rad2=0.0)


def _uncorrected_nm(system, j_total):
    """∬ over the controlled square of the piston-filtered PSD of all the turbulence (scipy)."""
    fc = system.cutoff_frequency

    def f(fy, fx):
        r = np.hypot(fx, fy)
        return (
            j_total
            * von_karman_unit_psd(r**2, system.wavelength_m, system.outer_scale_m)
            * piston_filter(np.array([r]), system.telescope_diameter_m)[0]
        )

    # the quadrant, split at 3/D where the piston filter turns over
    v = 0.0
    cut = 3.0 / system.telescope_diameter_m
    for lo, hi in ((0.0, cut), (cut, fc)):
        v += integrate.dblquad(f, lo, hi, 0.0, fc, epsabs=0, epsrel=1e-9)[0]
    v *= 4.0
    return np.sqrt(v) * system.wavelength_m * 1e9 / (2 * np.pi)


def test_one_layer_without_noise_is_fully_corrected():
    for h in (0.0, 5000.0, 15000.0):
        res = tomographic_error([h], [J0], NO_NOISE, [1.0, 4.0])
        unc = _uncorrected_nm(NO_NOISE, J0)
        assert np.all(res.tomography_nm < 1e-3 * unc)
        assert np.all(res.noise_nm == 0.0)


@pytest.mark.parametrize("lgs", [90_000.0, None])
def test_all_guide_stars_on_axis_without_noise(lgs):
    p = reference_profile("eso35-median")
    s = SystemConfig(noise_rad2=0.0, lgs_altitude_m=lgs)
    res = tomographic_error(p.heights_m, p.cn2dh, s, [0.0])
    assert res.tomography_nm[0] < 1e-3 * _uncorrected_nm(s, p.cn2dh.sum())


def test_layers_above_the_lgs_are_not_sensed():
    """A layer above the sodium layer is invisible: its whole (filtered) PSD stays."""
    s = SystemConfig(noise_rad2=0.0, lgs_altitude_m=20_000.0)
    res = tomographic_error([25_000.0], [J0], s, [2.0])
    assert np.isclose(res.total_nm[0], _uncorrected_nm(s, J0), rtol=2e-3)
    # with a sensed ground layer beside it, only the high layer is left
    both = tomographic_error([0.0, 25_000.0], [J0, J0], s, [2.0])
    assert np.isclose(both.total_nm[0], _uncorrected_nm(s, J0), rtol=2e-3)


def test_residual_never_exceeds_the_turbulence():
    p = reference_profile("eso35-q4")
    fx, fy = np.meshgrid(np.linspace(-1, 1, 41), np.linspace(-1, 1, 41))
    for s in (SystemConfig(), SystemConfig(noise_rad2=20.0), SystemConfig(lgs_altitude_m=None)):
        r = residual_psd(p.heights_m, p.cn2dh, s, fx, fy, 4.0)
        assert np.all(r.total <= r.turbulence * (1 + 1e-9) + 1e-300)
        assert np.all(r.tomography >= -1e-12 * r.turbulence.max())


def test_more_noise_never_lowers_the_error():
    p = reference_profile("eso35-median")
    noise = [0.0, 0.1, 0.5, 1.0, 2.0, 5.0, 20.0]
    tot = [
        tomographic_error(p.heights_m, p.cn2dh, SystemConfig(noise_rad2=n), [2.0]).total_nm[0]
        for n in noise
    ]
    assert np.all(np.diff(tot) > 0)


def test_noise_free_error_scales_as_r0_to_minus_five_sixths():
    p = reference_profile("eso35-q2")
    base = tomographic_error(p.heights_m, p.cn2dh, NO_NOISE, [1.0, 4.0])
    for c in (0.25, 3.0):  # J × c  ⇔  r0 × c^(-3/5)
        res = tomographic_error(p.heights_m, p.cn2dh * c, NO_NOISE, [1.0, 4.0])
        r0_ratio = c ** (-3 / 5)
        assert np.allclose(res.total_nm / base.total_nm, r0_ratio ** (-5 / 6), rtol=2e-3)


def test_parts_add_in_quadrature_and_batch_equals_single():
    p = reference_profile("eso35-q3")
    res = tomographic_error(
        p.heights_m, np.stack([p.cn2dh, 2 * p.cn2dh]), SystemConfig(), [1.0, 2.0, 4.0]
    )
    assert res.total_nm.shape == (2, 3)
    assert np.allclose(res.total_nm**2, res.tomography_nm**2 + res.noise_nm**2, rtol=1e-12)
    single = tomographic_error(p.heights_m, 2 * p.cn2dh, SystemConfig(), [4.0])
    assert np.isclose(single.total_nm[0], res.total_nm[1, 2], rtol=1e-12)


def test_zenith_angle_equals_stretched_profile_at_zenith():
    """At zenith angle γ (NGS) the model sees h sec γ and J sec γ."""
    p = reference_profile("eso35-median")
    g = 40.0
    x = 1 / np.cos(np.radians(g))
    a = tomographic_error(p.heights_m, p.cn2dh, SystemConfig(lgs_altitude_m=None, zenith_deg=g))
    b = tomographic_error(p.heights_m * x, p.cn2dh * x, SystemConfig(lgs_altitude_m=None))
    assert np.isclose(a.total_nm[0], b.total_nm[0], rtol=1e-9)


def test_wider_asterisms_give_larger_tomographic_error():
    p = reference_profile("eso35-median")
    res = tomographic_error(p.heights_m, p.cn2dh, SystemConfig(), [0.5, 1.0, 2.0, 3.0, 4.0])
    assert np.all(np.diff(res.tomography_nm) > 0)


def test_invalid_systems_name_the_field():
    with pytest.raises(SystemConfigError, match="asterism_diameter_arcmin"):
        SystemConfig(asterism_diameter_arcmin=11.0)
    with pytest.raises(SystemConfigError, match="n_lgs"):
        SystemConfig(n_lgs=0)
    with pytest.raises(SystemConfigError, match="telescope_diameter_m"):
        SystemConfig(telescope_diameter_m=-1.0)
    with pytest.raises(SystemConfigError, match="noise_rad2"):
        SystemConfig(noise_rad2=float("nan"))
    with pytest.raises(SystemConfigError, match="asterisms_arcmin"):
        tomographic_error([0.0], [J0], None, [1.0, 12.0])
