"""Percentile shifts, error-parameter correlations, representative selection and pairs on
constructed data with known answers."""

import json

import numpy as np
import pytest
from scipy import stats

from tomoscope.analysis import correlation as corr
from tomoscope.analysis import pairs as pr
from tomoscope.analysis import percentiles as pc
from tomoscope.analysis import selection as sel
from tomoscope.analysis.distribution import midrank_scores, percentile_of, percentile_ranks


def test_percentile_ranks_closed_form():
    np.testing.assert_allclose(percentile_ranks([30.0, 10.0, 20.0, 40.0]), [62.5, 12.5, 37.5, 87.5])
    np.testing.assert_allclose(percentile_ranks([1.0, 1.0]), [50.0, 50.0])


def test_percentile_of_and_midrank_scores_are_scipys_mean_kind():
    col = np.array([3.0, 1.0, 2.0, 2.0, 5.0, 2.0, 5.0])  # ties inside and at the top
    probes = np.array([0.5, 1.0, 2.0, 2.5, 5.0, 6.0])
    want = [stats.percentileofscore(col, v, kind="mean") for v in probes]
    np.testing.assert_allclose(percentile_of(np.sort(col), probes), want, rtol=1e-12)
    np.testing.assert_allclose([100 * midrank_scores(col, v).mean() for v in probes], want,
                               rtol=1e-12)
    np.testing.assert_allclose(percentile_ranks(col), percentile_of(np.sort(col), col),
                               rtol=1e-12)
    assert np.isnan(percentile_of(np.sort(col), [np.nan])).all()
    assert np.isnan(percentile_of([], [1.0])).all()


# -- percentile against percentile --------------------------------------------------------------

def test_percentile_shift_names_the_swapped_profiles():
    p = 100
    e1 = np.arange(1.0, p + 1)
    e4 = 3 * e1
    e4[[0, 99]] = e4[[99, 0]]  # the best and worst profiles at 1' swap places at 4'
    e = np.stack([e1, 2 * e1, e4], axis=1)
    ids = [f"p{i}" for i in range(p)]
    res = pc.percentile_shift(e, [1, 2, 4], 1, 4, n_named=2, ids=ids)
    assert set(res.movers.tolist()) == {0, 99}
    assert set(res.mover_ids) == {"p0", "p99"}
    np.testing.assert_allclose(sorted(res.shift[[0, 99]]), [-99.0, 99.0])
    assert np.count_nonzero(res.shift) == 2
    same = pc.percentile_shift(e, [1, 2, 4], 1, 2)
    assert same.spearman_rho == pytest.approx(1.0) and np.all(same.shift == 0)
    json.dumps(res.to_dict(), allow_nan=False)
    with pytest.raises(ValueError, match="b_arcmin: 3 arcmin"):
        pc.percentile_shift(e, [1, 2, 4], 1, 3)


# -- correlations and densities -------------------------------------------------------------

def _bivariate(rho, n=40_000, seed=0):
    rng = np.random.default_rng(seed)
    z = rng.standard_normal((n, 2))
    x = z[:, 0]
    y = rho * z[:, 0] + np.sqrt(1 - rho**2) * z[:, 1]
    return x, y


def test_correlation_coefficients_of_a_bivariate_normal():
    x, y = _bivariate(0.6)
    c = corr.correlations(100 + 10 * y, {"r0_m": 0.15 + 0.01 * x}, ["r0_m"])[0]
    assert c.pearson_r == pytest.approx(0.6, abs=0.015)
    # Spearman's rho of a bivariate normal: (6/π) arcsin(ρ/2)
    assert c.spearman_rho == pytest.approx(6 / np.pi * np.arcsin(0.3), abs=0.015)
    assert c.pearson_p < 1e-100


def test_highest_density_levels_enclose_their_fraction_and_match_the_ellipse():
    x, y = _bivariate(0.0)
    d = corr.density_2d(0.15 + 0.02 * x, 100 + 10 * y, "r0_m", bins=50)
    for f in (0.25, 0.5, 0.75):
        assert d.enclosed[f] == pytest.approx(f, abs=0.01)
    # the 50 % highest-density region of a standard normal is the circle r² < 2 ln 2
    xc = 0.5 * (d.x_edges[1:] + d.x_edges[:-1])
    yc = 0.5 * (d.y_edges_nm[1:] + d.y_edges_nm[:-1])
    r2 = ((xc[:, None] - 0.15) / 0.02) ** 2 + ((yc[None, :] - 100) / 10) ** 2
    inside = d.density >= d.levels[0.5]
    disagree = np.mean(inside != (r2 < 2 * np.log(2)))
    assert disagree < 0.02
    assert d.y_median_nm == pytest.approx(100, abs=0.2)
    # column medians of an independent pair sit at the overall median
    full = np.isfinite(d.x_bin_median_nm)
    mid = full & (np.abs(xc - 0.15) < 0.02)
    np.testing.assert_allclose(d.x_bin_median_nm[mid], 100, atol=1.0)
    json.dumps(d.to_dict(), allow_nan=False)  # empty columns' medians are None, not NaN


def test_error_vs_parameters_all_columns():
    x, y = _bivariate(-0.5, n=2000)
    params = {"r0_m": np.exp(0.1 * x), "theta0_arcsec": np.exp(0.1 * y),
              "heff_m": 5000 + x, "gl_fraction": 0.5 + 0.01 * y}
    out = corr.error_vs_parameters(100 + y, params, log_x=False)
    assert [c.parameter for c in out.correlations] == list(corr.PARAMETERS)
    assert out.correlations[1].spearman_rho == pytest.approx(1.0)
    with pytest.raises(ValueError, match="missing column 'heff_m'"):
        corr.correlations(y, {"r0_m": x}, ["r0_m", "heff_m"])


# -- selection --------------------------------------------------------------------------------

def test_selection_returns_the_profile_matching_by_construction():
    rng = np.random.default_rng(1)
    p = 101
    # each quantity is a permutation of the ranks 1..101; rank r is percentile 100 (r - 1/2) / 101
    e, r0, th = (rng.permutation(p).astype(float) + 1 for _ in range(3))
    for arr in (e, r0, th):
        for row, rank in ((7, 51.0), (8, 92.0)):  # profile 7 at the median, 8 at rank 92
            other = int(np.flatnonzero(arr == rank)[0])
            arr[[row, other]] = arr[[other, row]]
    out = sel.select_profiles(e, r0 * 0.002, th * 0.02, n=3)[0]
    assert out.index[0] == 7 and out.distance[0] == pytest.approx(0.0)
    assert out.percentiles["error"][0] == pytest.approx(50.0)
    assert out.values["r0"][0] == pytest.approx(51 * 0.002)
    assert np.all(np.diff(out.distance) > 0)
    t92 = 100 * 91.5 / 101
    hi = sel.select_profiles(e, r0, th, targets={"error": t92, "r0": t92, "theta0": t92})[0]
    assert hi.index[0] == 8 and hi.distance[0] == pytest.approx(0.0, abs=1e-12)


def test_selection_weights_and_joint_mode():
    p = 200
    rng = np.random.default_rng(2)
    e = rng.lognormal(5, 0.3, (p, 2))
    r0 = rng.lognormal(-2, 0.2, p)
    th = rng.lognormal(0.5, 0.2, p)
    only_err = sel.select_profiles(e, r0, th, [1, 4], targets={"error": 50},
                                   weights={"r0": 0, "theta0": 0}, n=1)
    assert len(only_err) == 2
    for s, col in zip(only_err, (0, 1), strict=True):
        pe = percentile_ranks(e[:, col])
        assert s.index[0] == np.argmin(np.abs(pe - 50))
    joint = sel.select_profiles(e, r0, th, [1, 4], joint=True, n=5, ids=[str(i) for i in range(p)])
    assert len(joint) == 1 and set(joint[0].percentiles) == {"error_1", "error_4", "r0", "theta0"}
    json.dumps(joint[0].to_dict(), allow_nan=False)
    with pytest.raises(ValueError, match="targets: unknown key 'seeing'"):
        sel.select_profiles(e, r0, th, targets={"seeing": 3})
    with pytest.raises(ValueError, match="r0_m"):
        sel.select_profiles(e, r0[:5], th)


# -- pairs ------------------------------------------------------------------------------------

def test_pairs_found_on_constructed_data():
    rng = np.random.default_rng(3)
    p = 3000
    # spread-out parameters: on a 10 % grid no two profiles are within 2 % ...
    r0 = 0.08 * 1.1 ** rng.permutation(p)[: p]  # distinct
    th = 1.0 * 1.1 ** rng.permutation(p)
    e = rng.uniform(100, 200, p)
    # ... except three planted twins, with error differences 300, 200 and 5 nm
    for k, (a, b, de) in enumerate(((10, 11, 300.0), (20, 21, 200.0), (30, 31, 5.0))):
        r0[b] = r0[a] * (1 + 0.01 * (k + 1) / 3)
        th[b] = th[a] * (1 - 0.01)
        e[a], e[b] = 150 + de, 150
    res = pr.similar_pairs(r0, th, e, 0.02, 0.02, n_pairs=10)
    assert res.n_similar == 3
    assert list(zip(res.i.tolist(), res.j.tolist(), strict=True)) == [(10, 11), (20, 21), (30, 31)]
    np.testing.assert_allclose(res.delta_nm, [300, 200, 5])
    tight = pr.similar_pairs(r0, th, e, 0.005, 0.02)
    assert tight.n_similar == 1  # only the first twin has r0 within 0.5 %
    json.dumps(res.to_dict(), allow_nan=False)


def test_pairs_match_brute_force_and_distinct():
    rng = np.random.default_rng(4)
    p = 400
    r0 = rng.lognormal(-2, 0.2, p)
    th = rng.lognormal(0.5, 0.2, p)
    e = rng.lognormal(5, 0.3, p)
    tol = 0.03
    lr, lt = np.log(r0), np.log(th)
    ok = ((np.abs(lr[:, None] - lr[None, :]) <= np.log1p(tol))
          & (np.abs(lt[:, None] - lt[None, :]) <= np.log1p(tol)))
    iu = np.triu_indices(p, 1)
    mask = ok[iu]
    d = np.abs(e[:, None] - e[None, :])[iu][mask]
    res = pr.similar_pairs(r0, th, e, tol, tol, n_pairs=5, distinct=False)
    assert res.n_similar == mask.sum()
    np.testing.assert_allclose(res.delta_nm, np.sort(d)[::-1][:5])
    dist = pr.similar_pairs(r0, th, e, tol, tol, n_pairs=50)
    both = np.concatenate([dist.i, dist.j])
    assert both.size == np.unique(both).size
    with pytest.raises(ValueError, match="theta0_rtol"):
        pr.similar_pairs(r0, th, e, 0.02, 0.0)


def test_correlation_p_values_agree_with_scipy():
    from scipy import stats

    x, y = _bivariate(0.05, n=500, seed=9)
    c = corr.correlations(y, {"r0_m": x}, ["r0_m"])[0]
    ref_p, ref_s = stats.pearsonr(x, y), stats.spearmanr(x, y)
    assert c.pearson_r == pytest.approx(ref_p.statistic, rel=1e-10)
    assert c.pearson_p == pytest.approx(ref_p.pvalue, rel=1e-6)
    assert c.spearman_rho == pytest.approx(ref_s.statistic, rel=1e-10)
    assert c.spearman_p == pytest.approx(ref_s.pvalue, rel=1e-6)


def test_pairs_greedy_choice_past_the_sorted_head_is_the_full_sort_one():
    # 1500 profiles all similar (1.1 M pairs), one of them an outlier: its 1499 pairs lead the
    # order, so the distinct choice runs past the first sorted block; rounded errors give ties
    rng = np.random.default_rng(5)
    p = 1500
    r0 = 0.15 * (1 + 0.001 * rng.random(p))
    th = 1.8 * (1 + 0.001 * rng.random(p))
    e = np.round(rng.uniform(80, 90, p), 1)
    e[0] = 1000.0
    res = pr.similar_pairs(r0, th, e, 0.02, 0.02, n_pairs=8)
    iu = np.triu_indices(p, 1)
    d = np.abs(e[iu[0]] - e[iu[1]])
    used, want = set(), []
    for q in np.lexsort((np.arange(d.size), -d)):  # largest first, ties in row order
        a, b = int(iu[0][q]), int(iu[1][q])
        if a in used or b in used:
            continue
        used |= {a, b}
        want.append(d[q])
        if len(want) == 8:
            break
    assert res.n_similar == d.size
    np.testing.assert_array_equal(res.delta_nm, want)
    assert res.i[0] == 0 and np.unique(np.concatenate([res.i, res.j])).size == 16
