"""Scaling fit, averaging study and compression sweep: constructed data with known answers,
and the real engine on small inputs."""

import json

import numpy as np
import pytest

from tomoscope.analysis import averaging as avg
from tomoscope.analysis import compression_sweep as comp
from tomoscope.analysis import scaling as sc
from tomoscope.analysis.distribution import percentile_ranks
from tomoscope.atmosphere.compression import equivalent_layers
from tomoscope.fourier import SystemConfig, tomographic_error

H20 = np.arange(20) * 1000.0


def _profiles(n, seed=0, heights=H20):
    rng = np.random.default_rng(seed)
    j = rng.lognormal(-33.5, 1.0, (n, heights.size))
    j[:, 0] += 1.5e-13
    return j


# -- scaling ----------------------------------------------------------------------------------

def test_fit_recovers_model_parameters():
    t = sc.DEFAULT_DIAMETERS_ARCMIN
    alpha = np.array([5000.0, 20_000.0, 800.0])
    beta = np.array([5 / 3, 2.0, 1.2])
    s0 = np.array([60.0, 30.0, 100.0])
    e = np.sqrt(alpha[:, None] * t[None, :] ** beta[:, None] + s0[:, None] ** 2)
    fit = sc.fit_scaling(t, e)
    np.testing.assert_allclose(fit.alpha, alpha, rtol=1e-5)
    np.testing.assert_allclose(fit.beta, beta, rtol=1e-6)
    np.testing.assert_allclose(fit.sigma0_nm, s0, rtol=1e-5)
    assert np.all(fit.max_abs_residual < 1e-6) and not fit.flag.any()
    np.testing.assert_allclose(fit.model_nm(t), e, rtol=1e-6)
    json.dumps(fit.to_dict(), allow_nan=False)


def test_fit_with_noise_and_flag_where_the_model_fails():
    t = sc.DEFAULT_DIAMETERS_ARCMIN
    rng = np.random.default_rng(0)
    good = np.sqrt((3000 * t**1.8 + 50.0**2) * (1 + 0.005 * rng.standard_normal(t.size)))
    step = np.where(t < 2, 100.0, 300.0)  # a jump no power law follows
    fit = sc.fit_scaling(t, np.stack([good, step]))
    assert fit.beta[0] == pytest.approx(1.8, abs=0.03)
    assert fit.flag.tolist() == [False, True]
    assert fit.max_abs_residual[1] > sc.RESIDUAL_THRESHOLD


def test_fit_bad_input():
    with pytest.raises(ValueError, match="diameters_arcmin"):
        sc.fit_scaling([1, 1, 2], [1.0, 1.0, 2.0])
    with pytest.raises(ValueError, match="errors_nm"):
        sc.fit_scaling([0, 1, 2], [1.0, 0.0, 2.0])


def test_scaling_with_the_engine():
    j = _profiles(2)
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    fit = sc.asterism_scaling(H20, j, diameters_arcmin=t)
    direct = tomographic_error(H20, j, None, t).total_nm
    np.testing.assert_allclose(fit.errors_nm, direct, rtol=1e-12)
    assert np.all(np.diff(fit.errors_nm, axis=1) > 0)  # wider asterism, larger error
    # the fitted floor is the Θ = 0 error, where only propagated noise is left
    np.testing.assert_allclose(fit.sigma0_nm, direct[:, 0], rtol=0.05)


# -- averaging ----------------------------------------------------------------------------------

def test_nearest_to_joint_median_by_construction():
    p = 101
    rng = np.random.default_rng(5)
    r0, th, e = (rng.permutation(p) + 1.0 for _ in range(3))
    for arr in (r0, th, e):  # row 42 at the median of all three
        other = int(np.flatnonzero(arr == 51)[0])
        arr[[42, other]] = arr[[other, 42]]
    idx, d = avg.nearest_to_joint_median(r0, th, e, n=10)
    assert idx[0] == 42 and d[0] == 0.0
    expect = np.sqrt(sum((percentile_ranks(a) - 50) ** 2 for a in (r0, th, e)))
    np.testing.assert_allclose(d, np.sort(expect)[:10])


def test_averaging_identical_profiles_changes_nothing():
    one = _profiles(1)[0]
    j = np.tile(one, (12, 1))
    e = tomographic_error(H20, one, None, [2.0]).total_nm[0]
    res = avg.averaging_study(H20, j, np.full(12, e), 2.0, n=12)
    for kind in ("mean", "median"):
        s = res.stats[kind]
        np.testing.assert_allclose(s["error_nm"], e, rtol=1e-9)
        np.testing.assert_allclose(s["r0_m"], res.stats["mean"]["r0_m"][0], rtol=1e-12)
    np.testing.assert_allclose(res.mean_cn2dh, j, rtol=1e-12)
    np.testing.assert_allclose(res.median_cn2dh, j, rtol=1e-12)
    json.dumps(res.to_dict(), allow_nan=False)


def test_averaging_uses_the_evaluator_and_orders_by_distance():
    j = _profiles(60, seed=2)
    e = np.linspace(100, 200, 60)
    calls = []

    def fake(h, cn2dh, ast):  # error proportional to Σ J: lets the means be checked exactly
        calls.append(cn2dh.shape)
        return 1e15 * cn2dh.sum(axis=-1)[..., None] * np.ones(len(ast))

    res = avg.averaging_study(H20, j, e, 1.0, n=50, evaluate=fake)
    assert calls == [(100, 20)]  # 50 means and 50 medians in one call
    sel = j[res.index]
    np.testing.assert_allclose(res.stats["mean"]["error_nm"],
                               1e15 * np.cumsum(sel.sum(1)) / np.arange(1, 51), rtol=1e-12)
    assert np.all(np.diff(res.distance) >= 0)
    # the median profiles all carry the database's median Σ J
    np.testing.assert_allclose(res.median_cn2dh.sum(1), np.median(j.sum(1)), rtol=1e-12)


# -- compression sweep ----------------------------------------------------------------------

def test_evaluate_ragged_batches_on_the_union_grid():
    calls = []

    def fake(h, cn2dh, ast):  # a per-profile quantity that depends on altitudes and strengths
        calls.append(h.size)
        assert np.all(np.diff(h) > 0)
        return np.repeat((cn2dh * h).sum(-1, keepdims=True), len(ast), axis=-1)

    h = np.array([[0.0, 10.0, np.nan], [0.0, 10.0, np.nan], [0.0, 5.0, 20.0], [1.0, 2.0, 3.0]])
    j = np.array([[1.0, 1.0, 0.0], [2.0, 1.0, 0.0], [1.0, 1.0, 1.0], [1.0, 1.0, 1.0]])
    out = comp.evaluate_ragged(h, j, np.array([1.0, 2.0]), fake)
    np.testing.assert_allclose(out[:, 0], [10.0, 10.0, 25.0, 6.0])
    assert calls == [7]  # one call on the 7 distinct altitudes
    calls.clear()
    out2 = comp.evaluate_ragged(h, j, np.array([1.0]), fake, max_union_layers=4)
    np.testing.assert_allclose(out2[:, 0], out[:, 0])
    assert calls == [4, 3]


def test_union_batching_matches_separate_engine_calls():
    j = _profiles(3, seed=7)
    c = equivalent_layers(H20, j, 4)
    ast = np.array([2.0])
    batched = comp.evaluate_ragged(c.heights_m, c.cn2dh, ast, lambda h, jj, a:
                                   tomographic_error(h, jj, None, a).total_nm)
    for i in range(3):
        hh, jj = c.layers(i)
        np.testing.assert_allclose(batched[i], tomographic_error(hh, jj, None, ast).total_nm,
                                   rtol=5e-3)


def test_compression_sweep_limits_with_the_engine():
    j = _profiles(3, seed=4)
    quiet = SystemConfig(noise_rad2=0.0)
    res = comp.compression_sweep(H20, j, [2.0], n_layers=[1, 20], sample=None, system=quiet)
    # one equivalent layer: tomography is exact without noise
    assert res.error_percentiles_nm[0, :, 0].max() < 0.02 * res.reference_percentiles_nm[0, 0]
    # as many slabs as input layers: the profile itself
    np.testing.assert_allclose(res.ratio_percentiles[1], 1.0, rtol=1e-6)
    json.dumps(res.to_dict(), allow_nan=False)


def test_compression_sweep_sample_is_seeded():
    j = _profiles(30, seed=1)

    def fake(h, cn2dh, ast):
        return np.ones(cn2dh.shape[:-1] + (len(ast),))

    a = comp.compression_sweep(H20, j, [1.0], [2, 5], sample=7, seed=3, evaluate=fake)
    b = comp.compression_sweep(H20, j, [1.0], [2, 5], sample=7, seed=3, evaluate=fake)
    assert a.sample_index.size == 7 and np.array_equal(a.sample_index, b.sample_index)
    with pytest.raises(ValueError, match="n_layers"):
        comp.compression_sweep(H20, j, [1.0], [0], evaluate=fake)
