"""The fast kernels against the general path: same algebra, same nodes, same numbers."""

import numpy as np
import pytest

from tomoscope.atmosphere.reference import reference_profile
from tomoscope.fourier import SystemConfig, engine, plan, refine, tomographic_error
from tomoscope.fourier.quadrature import MAX_LEVEL, mirror_angles, polar_rule
from tomoscope.fourier.reference import residual_psd


@pytest.mark.parametrize("system", [SystemConfig(), SystemConfig(n_lgs=4, lgs_altitude_m=None),
                                    SystemConfig(noise_rad2=0.0)])
@pytest.mark.parametrize("n_profiles", [1, 12])
def test_real_symmetric_kernel_equals_complex_kernel(system, n_profiles):
    p = reference_profile("eso35-q4")
    j = np.tile(p.cn2dh, (n_profiles, 1)) * np.linspace(0.5, 2.0, n_profiles)[:, None]
    a = tomographic_error(p.heights_m, j, system, [1.0, 4.0])
    b = tomographic_error(p.heights_m, j, system, [1.0, 4.0], kernel="general")
    assert np.array_equal(a.level, b.level)
    assert np.allclose(a.total_nm, b.total_nm, rtol=1e-9)
    assert np.allclose(a.noise_nm, b.noise_nm, rtol=1e-9)


@pytest.mark.parametrize("n_profiles, system", [
    *((n, SystemConfig()) for n in (1, 3, 8, 13, 40, 150)),
    *((n, SystemConfig(n_lgs=3)) for n in (1, 13, 150)),
    (40, SystemConfig(n_lgs=5, lgs_altitude_m=None)),
    (20, SystemConfig(n_lgs=1)),
    *((40, SystemConfig(n_lgs=k)) for k in (2, 4, 7, 8)),
    (40, SystemConfig(n_lgs=6, lgs_altitude_m=None)),
    *((40, SystemConfig(n_lgs=k)) for k in (9, 10)),  # above MAX_UNROLLED: the generic kernels
])
def test_lane_kernel_equals_the_one_profile_kernel(n_profiles, system):
    """Many profiles go through the kernels that run lanes of profiles at once (8 to 64 lanes,
    the columns padded to a multiple of the lane count, refined subsets gathered per level), a
    few through those that run lanes of nodes (a partial last group of nodes), with the real
    symmetric solve (even K) or the complex Hermitian one (odd K), written out for each K up to
    MAX_UNROLLED (unrolled.py) and generic above: same numbers as one profile and one node at a
    time."""
    names = ["eso35-median", "eso35-q1", "eso35-q2", "eso35-q3", "eso35-q4"]
    profiles = [reference_profile(n) for n in names]
    h = profiles[0].heights_m
    rng = np.random.default_rng(n_profiles)
    j = np.array([profiles[i % 5].cn2dh for i in range(n_profiles)])
    j *= rng.uniform(0.3, 3.0, size=j.shape)  # different shapes, so levels differ
    s = system
    a = tomographic_error(h, j, s, [1.0, 4.0])
    b = tomographic_error(h, j, s, [1.0, 4.0], kernel="scalar")
    assert np.array_equal(a.level, b.level)
    assert np.allclose(a.total_nm, b.total_nm, rtol=1e-12)
    assert np.allclose(a.noise_nm, b.noise_nm, rtol=1e-12)


@pytest.mark.parametrize("n_lgs", [6, 5, 3])
def test_kernel_on_its_nodes_equals_the_direct_formula(n_lgs):
    """Integrating the general path's R(f) with the same rule gives the kernel's sum.

    This checks the χ table and its interpolation, the slot bookkeeping and the solve: the only
    difference left is the table interpolation (6-point Lagrange), ~1e-6 relative.
    """
    p = reference_profile("eso35-median")
    s = SystemConfig(n_lgs=n_lgs)
    level = 2
    rule = polar_rule(s.cutoff_frequency, level, n_lgs)
    r = residual_psd(p.heights_m, p.cn2dh, s, rule.fx, rule.fy, 2.0)
    direct = np.sqrt(np.dot(rule.weights, r.total)) * s.wavelength_m * 1e9 / (2 * np.pi)
    with pytest.MonkeyPatch.context() as mp:  # one level only: START_LEVEL = MAX_LEVEL
        for module in (refine, plan, engine):
            if hasattr(module, "START_LEVEL"):
                mp.setattr(module, "START_LEVEL", level)
            if hasattr(module, "MAX_LEVEL"):
                mp.setattr(module, "MAX_LEVEL", level)
        fast = tomographic_error(p.heights_m, p.cn2dh, s, [2.0])
    assert np.isclose(fast.total_nm[0], direct, rtol=2e-6)


@pytest.mark.parametrize("n_stars", [1, 3, 4, 5, 6, 8])
def test_quadrature_rule_integrates_polynomials_over_the_square(n_stars):
    """∬ 1 = 4 fc² and ∬ |f|² = 8 fc⁴/3 over the square; the corners' map r_e(θ) is not a
    polynomial in θ, so exactness is to the Gauss rule's accuracy there: ~1e-5 with the three
    nodes of the coarsest level's corner panels, 1e-6 from level 2 on."""
    for level in range(MAX_LEVEL + 1):
        r = polar_rule(1.0, level, n_stars)
        tol = 1e-4 if level < 2 else 1e-6
        assert np.isclose(r.weights.sum(), 4.0, rtol=tol)
        assert np.isclose(np.dot(r.weights, r.fx**2 + r.fy**2), 8 / 3, rtol=tol)
        assert np.all(r.fx >= 0) and np.all(r.fy >= 0)
        assert np.all(np.maximum(r.fx, r.fy) < 1.0)
        assert np.all(r.weights > 0)


@pytest.mark.parametrize("n_stars, edges_deg", [(6, [0, 30, 60, 90]), (3, [0, 30, 60, 90]),
                                                (4, [0, 45, 90]), (5, [0, 18, 36, 54, 72, 90]),
                                                (1, [0, 90]), (2, [0, 90])])
def test_angular_panels_end_on_the_asterism_mirror_lines(n_stars, edges_deg):
    assert np.allclose(np.degrees(mirror_angles(n_stars)), edges_deg)


def test_written_out_kernels_are_what_the_generator_writes():
    """unrolled.py is generated: it must be the generator's current output (after a change to
    unrolled_gen.py, run ``python -m tomoscope.fourier.unrolled_gen``)."""
    from tomoscope.fourier import unrolled_gen

    assert unrolled_gen.TARGET.read_text(encoding="utf-8") == unrolled_gen.source()


def test_every_number_of_stars_up_to_max_unrolled_has_its_kernel():
    from tomoscope.fourier import unrolled, unrolled_gen

    ks = sorted([*unrolled.CENTROSYMMETRIC_LANES, *unrolled.GENERAL_LANES])
    assert unrolled.MAX_UNROLLED == unrolled_gen.MAX_UNROLLED
    assert ks == list(range(1, unrolled.MAX_UNROLLED + 1))
