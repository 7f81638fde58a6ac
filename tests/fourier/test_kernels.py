"""The fast kernels against the general path: same algebra, same nodes, same numbers."""

import numpy as np
import pytest

from tomoscope.atmosphere.reference import reference_profile
from tomoscope.fourier import SystemConfig, tomographic_error
from tomoscope.fourier import engine as eng
from tomoscope.fourier.quadrature import polar_rule
from tomoscope.fourier.reference import residual_psd


@pytest.mark.parametrize("system", [SystemConfig(), SystemConfig(n_lgs=4, lgs_altitude_m=None),
                                    SystemConfig(noise_rad2=0.0)])
def test_real_symmetric_kernel_equals_complex_kernel(system):
    p = reference_profile("eso35-q4")
    a = tomographic_error(p.heights_m, p.cn2dh, system, [1.0, 4.0])
    b = tomographic_error(p.heights_m, p.cn2dh, system, [1.0, 4.0], kernel="general")
    assert np.array_equal(a.level, b.level)
    assert np.allclose(a.total_nm, b.total_nm, rtol=1e-9)
    assert np.allclose(a.noise_nm, b.noise_nm, rtol=1e-9)


@pytest.mark.parametrize("n_lgs", [6, 5, 3])
def test_kernel_on_its_nodes_equals_the_direct_formula(n_lgs):
    """Integrating the general path's R(f) with the same rule gives the kernel's sum.

    This checks the χ table and its interpolation, the slot bookkeeping and the solve: the only
    difference left is the table interpolation (6-point Lagrange), ~1e-6 relative.
    """
    p = reference_profile("eso35-median")
    s = SystemConfig(n_lgs=n_lgs)
    level = 2
    rule = polar_rule(s.cutoff_frequency, level)
    r = residual_psd(p.heights_m, p.cn2dh, s, rule.fx, rule.fy, 2.0)
    direct = np.sqrt(np.dot(rule.weights, r.total)) * s.wavelength_m * 1e9 / (2 * np.pi)
    old = eng.START_LEVEL, eng.MAX_LEVEL
    try:
        eng.START_LEVEL = level
        eng.MAX_LEVEL = level
        fast = tomographic_error(p.heights_m, p.cn2dh, s, [2.0])
    finally:
        eng.START_LEVEL, eng.MAX_LEVEL = old
    assert np.isclose(fast.total_nm[0], direct, rtol=2e-6)


def test_quadrature_rule_integrates_polynomials_and_nests():
    for level in range(4):
        r = polar_rule(1.0, level)
        if level >= 1:
            assert np.isclose(r.weights.sum(), 4.0, rtol=1e-10)
            assert np.isclose(np.dot(r.weights, r.fx**2 + r.fy**2), 8 / 3, rtol=1e-9)
        assert np.all(r.fx >= 0) and np.all(r.fy >= 0)
        assert np.all(np.maximum(r.fx, r.fy) < 1.0)
        # the coarse weights sit on a subset of the nodes
        assert np.count_nonzero(r.weights_coarse) < r.size
