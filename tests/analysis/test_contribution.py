"""Layer-group costs against closed forms and exact limits."""

import numpy as np
import pytest
from scipy import integrate

from tomoscope.analysis._engine import engine_evaluator
from tomoscope.analysis.contribution import layer_group_costs
from tomoscope.fourier import SystemConfig
from tomoscope.fourier.spectrum import piston_filter, von_karman_unit_psd

J0 = 3.3e-13


def _uncorrected_nm(system: SystemConfig, j_total: float) -> float:
    """∬ over the controlled square of the piston-filtered PSD of all the turbulence (scipy)."""
    fc = system.cutoff_frequency

    def f(fy: float, fx: float) -> float:
        r = np.hypot(fx, fy)
        return float(j_total * von_karman_unit_psd(r**2, system.wavelength_m, system.outer_scale_m)
                     * piston_filter(np.array([r]), system.telescope_diameter_m)[0])

    v = 0.0
    cut = 3.0 / system.telescope_diameter_m
    for lo, hi in ((0.0, cut), (cut, fc)):
        v += integrate.dblquad(f, lo, hi, 0.0, fc, epsabs=0, epsrel=1e-9)[0]
    return float(np.sqrt(4.0 * v) * system.wavelength_m * 1e9 / (2 * np.pi))


def test_a_layer_above_the_lgs_costs_its_whole_uncorrected_error():
    """Ground layer + a layer above a 20 km LGS, no noise: the ground layer is corrected exactly
    (one sensed layer), the high one not at all (it is not sensed), so the full error is the high
    layer's uncorrected error, removing it leaves nothing, removing the ground changes nothing."""
    s = SystemConfig(noise_rad2=0.0, lgs_altitude_m=20_000.0)
    h = np.array([0.0, 500.0, 5000.0, 25_000.0])
    j = np.array([J0, 0.0, 0.0, J0])
    res = layer_group_costs(h, j, [2.0], engine_evaluator(s))
    unc = _uncorrected_nm(s, J0)
    assert res.labels == ["0–1 km", "≥ 14 km"]  # groups without turbulence are left out
    np.testing.assert_allclose(res.cn2_share, [0.5, 0.5])
    assert res.full_nm[0] == pytest.approx(unc, rel=2e-3)
    ground, high = 0, 1
    assert res.without_nm[high, 0] < 1e-3 * unc  # ground alone: one layer, fully corrected
    assert res.alone_nm[ground, 0] < 1e-3 * unc
    assert res.without_nm[ground, 0] == pytest.approx(unc, rel=2e-3)
    assert res.alone_nm[high, 0] == pytest.approx(unc, rel=2e-3)
    # the high layer costs all of σ², the ground layer nothing
    assert res.cost_nm2[high, 0] == pytest.approx(unc**2, rel=5e-3)
    assert abs(res.cost_nm2[ground, 0]) < 5e-3 * unc**2


def test_costs_scale_with_the_turbulence_strength_without_noise():
    """Without noise the MMSE residual of a profile scales as its strength (σ² ∝ J, r0^(-5/3)):
    every variant's σ², hence every group's cost, scales by the same factor."""
    from tomoscope.atmosphere.reference import reference_profile

    s = SystemConfig(noise_rad2=0.0)
    p = reference_profile("eso35-median")
    ev = engine_evaluator(s)
    one = layer_group_costs(p.heights_m, p.cn2dh, [2.0], ev)
    four = layer_group_costs(p.heights_m, 4.0 * p.cn2dh, [2.0], ev)
    assert one.labels == four.labels and len(one.labels) == 5
    np.testing.assert_allclose(four.full_nm**2, 4.0 * one.full_nm**2, rtol=1e-2)
    np.testing.assert_allclose(four.without_nm**2, 4.0 * one.without_nm**2, rtol=1e-2)
    np.testing.assert_allclose(four.cost_nm2, 4.0 * one.cost_nm2, rtol=2e-2,
                               atol=1e-3 * one.full_nm[0] ** 2)
    # removing turbulence never adds error: the full profile's reconstructor applied to the rest
    # leaves each remaining layer's residual term as it was, and the MMSE does no worse
    assert np.all(one.cost_nm2 > -1e-2 * one.full_nm[0] ** 2)


def test_layer_group_costs_rejects_an_empty_profile():
    with pytest.raises(ValueError, match="cn2dh"):
        layer_group_costs([0.0, 1000.0], [0.0, 0.0], [1.0], engine_evaluator(None))
