"""The synthetic Paranal-like generator: determinism, structure, physics and calibration.

Tolerances are those of docs/generator.md: the model (a large sample of many short nights, so
that night-to-night sampling noise is small) must sit close to the published statistics; the
default 83-night database within the scatter expected of 83 nights (measured over seeds, see
the docs).
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from scipy.stats import spearmanr

from tomoscope.atmosphere import generator as gen
from tomoscope.atmosphere import profile as prof
from tomoscope.atmosphere.generator import (
    LAYER_WINDOWS_M,
    calibration_report,
    format_calibration_report,
    generate_paranal,
    paranal_sample,
)

# (quantity prefix) -> (kind, tolerance): "rel" relative to the target, "abs" absolute.
MODEL_TOLERANCE = {
    "median r0": ("rel", 0.03),
    "median seeing": ("rel", 0.03),
    "median tau0": ("rel", 0.05),
    "fraction below 1 km: median": ("abs", 0.015),
    "fraction below 1 km: 1st": ("abs", 0.02),
    "fraction below 1 km: 99th": ("abs", 0.01),
    "share of the below-1-km": ("abs", 0.02),
    "background share": ("abs", 0.02),
    "median altitude": ("rel", 0.03),
    "median strength": ("rel", 0.10),
    "95th pct strength": ("rel", 0.12),
}
DEFAULT_DB_TOLERANCE = {
    "median r0": ("rel", 0.06),
    "median seeing": ("rel", 0.06),
    "median tau0": ("rel", 0.10),
    "fraction below 1 km: median": ("abs", 0.04),
    "fraction below 1 km: 1st": ("abs", 0.08),
    "fraction below 1 km: 99th": ("abs", 0.02),
    "share of the below-1-km": ("abs", 0.03),
    "background share": ("abs", 0.07),
    "median altitude": ("rel", 0.08),
    "median strength": ("rel", 0.42),
    "95th pct strength": ("rel", 0.25),
}
THETA0_RATIO_RANGE = {"model": (1.10, 1.25), "default": (1.05, 1.30)}
"""The documented shortfall: with the published layer statistics θ0 comes out ~17 % high."""


@pytest.fixture(scope="module")
def default_sample() -> gen.ParanalSample:
    return paranal_sample()


@pytest.fixture(scope="module")
def model_sample() -> gen.ParanalSample:
    return paranal_sample(n_nights=4000, profiles_per_night=10, seed=11)


def _check(rows: list[gen.CalibrationRow], tol: dict[str, tuple[str, float]],
           theta_range: tuple[float, float]) -> list[str]:
    bad = []
    checked = 0
    for r in rows:
        if r.target is None:
            continue
        if r.quantity.startswith("median theta0"):
            lo, hi = theta_range
            checked += 1
            if not lo <= r.generated / r.target <= hi:
                bad.append(f"{r.quantity}: {r.generated:.4g} vs {r.target}")
            continue
        rule = next((v for k, v in tol.items() if k in r.quantity), None)
        if rule is None:
            continue  # the 600 m / 2 km mean- and median-profile figures are reported only
        checked += 1
        kind, t = rule
        dev = abs(r.generated - r.target) / (r.target if kind == "rel" else 1.0)
        if dev > t:
            bad.append(f"{r.quantity}: {r.generated:.4g} vs {r.target} ({kind} dev {dev:.3f})")
    assert checked == 24  # 3 medians, θ0, 3 + 1 ground-layer rows, background, 5 x 3 layer rows
    return bad


def test_model_is_calibrated(model_sample: gen.ParanalSample) -> None:
    rows = calibration_report(model_sample.profiles, model_sample.layers)
    assert _check(rows, MODEL_TOLERANCE, THETA0_RATIO_RANGE["model"]) == []


def test_default_database_is_calibrated(default_sample: gen.ParanalSample) -> None:
    rows = calibration_report(default_sample.profiles, default_sample.layers)
    assert _check(rows, DEFAULT_DB_TOLERANCE, THETA0_RATIO_RANGE["default"]) == []


def test_report_without_layers_and_formatting(default_sample: gen.ParanalSample) -> None:
    rows = calibration_report(default_sample.profiles)
    names = [r.quantity for r in rows]
    assert not any("layer" in n and "km):" in n for n in names)
    assert "fraction below 0.6 km: mean profile" in names
    assert "fraction below 2 km: median profile" in names
    # The report recomputes from the profiles: its fraction below 1 km is the data's.
    f1 = prof.ground_fraction(default_sample.profiles.cn2dh, default_sample.profiles.heights_m)
    row = next(r for r in rows if r.quantity == "fraction below 1 km: median")
    assert row.generated == pytest.approx(np.median(f1))
    text = format_calibration_report(rows).splitlines()
    # An aligned table: header, rule and every row have the same width, one row per statistic.
    assert len(text) == len(rows) + 2
    assert len({len(line) for line in text}) == 1


def test_deterministic_and_seed_dependent() -> None:
    a = generate_paranal(n_nights=4, n_profiles=300, seed=5)
    b = generate_paranal(n_nights=4, n_profiles=300, seed=5)
    c = generate_paranal(n_nights=4, n_profiles=300, seed=6)
    assert np.array_equal(a.cn2dh, b.cn2dh)
    assert a.wind_speed_m_s is not None and b.wind_speed_m_s is not None
    assert np.array_equal(a.wind_speed_m_s, b.wind_speed_m_s)
    assert a.meta.equals(b.meta)
    assert not np.allclose(a.cn2dh, c.cn2dh, rtol=0.01, atol=0.0)


def test_full_size_structure_and_speed() -> None:
    t0 = time.perf_counter()
    ps = generate_paranal()
    elapsed = time.perf_counter() - t0
    # ~0.5 s on an idle 2-core machine; the bound leaves room for a busy CI runner.
    assert elapsed < 10.0
    assert ps.cn2dh.shape == (10691, 100)
    assert np.array_equal(ps.heights_m, np.arange(100) * 250.0)
    nights = ps.meta["night"]
    assert nights.nunique() == 83
    counts = nights.value_counts()
    assert counts.min() >= 1 and counts.sum() == 10691
    assert 100 <= counts.median() <= 160  # about 129 a night
    assert ps.meta["id"].str.fullmatch(r"N\d{2}-\d{4}").all()
    assert ps.meta["id"].iloc[0] == "N01-0001"
    assert (ps.meta["source"] == "synthetic-paranal v2").all()
    assert ps.meta["time"].str.fullmatch(r"\d{4}-\d{2}-\d{2}T\d{2}:\d{2}:\d{2}Z").all()
    times = ps.meta["time"].str.rstrip("Z").astype("datetime64[s]")
    for _, idx in ps.meta.groupby("night").groups.items():
        t = times[idx].to_numpy()
        assert np.all(np.diff(t) > np.timedelta64(0, "s"))
        # The night label is the local (UTC-4) date of the evening.
        local = (t - np.timedelta64(4, "h")).astype("datetime64[D]")
        assert np.all((local == np.datetime64(nights[idx[0]])) |
                      (local == np.datetime64(nights[idx[0]]) + 1))
        assert (t[-1] - t[0]) <= np.timedelta64(11, "h")


def test_counts_options_and_errors() -> None:
    ps = generate_paranal(n_nights=3, profiles_per_night=7, seed=1)
    assert len(ps) == 21 and (ps.meta["night"].value_counts() == 7).all()
    assert len(generate_paranal(n_nights=2, profiles_per_night=5, n_profiles=10)) == 10
    with pytest.raises(ValueError, match="n_profiles"):
        generate_paranal(n_nights=2, profiles_per_night=5, n_profiles=11)
    with pytest.raises(ValueError, match="n_nights"):
        generate_paranal(n_nights=0)
    with pytest.raises(ValueError, match="n_profiles"):
        generate_paranal(n_nights=10, n_profiles=5)
    with pytest.raises(ValueError, match="heights_m"):
        generate_paranal(n_nights=1, n_profiles=3, heights_m=np.arange(3) * 100.0)


def test_ground_layer_structure(default_sample: gen.ParanalSample) -> None:
    ps, layers = default_sample.profiles, default_sample.layers
    j, h = ps.cn2dh, ps.heights_m
    assert np.all(j >= 0) and np.all(np.isfinite(j))
    low = j[:, h < 1000.0]
    # Above the lowest bin the rest of the ground layer decays with altitude.
    assert np.all(np.diff(low[:, 1:], axis=1) <= 0)
    share = low[:, 0] / low.sum(axis=1)
    assert np.percentile(share, 5) > 0.45 and np.percentile(share, 95) < 0.9
    # Free-atmosphere Σ J is the background share plus the thin layers, as drawn.
    free = j[:, h >= 1000.0].sum(axis=1) / j.sum(axis=1)
    assert free == pytest.approx(layers.fraction.sum(axis=1) / (1 - layers.background_fraction),
                                 rel=1e-9)


def test_layers_in_their_windows(default_sample: gen.ParanalSample) -> None:
    layers = default_sample.layers
    for i, (lo, hi) in enumerate(LAYER_WINDOWS_M):
        assert np.all((layers.heights_m[:, i] >= lo) & (layers.heights_m[:, i] <= hi))
    assert np.all((layers.fwhm_m >= 800.0) & (layers.fwhm_m <= 1600.0))
    # FWHM uniform in 0.8-1.6 km: its quartiles near 1.0, 1.2 and 1.4 km.
    q = np.percentile(layers.fwhm_m, [25, 50, 75])
    assert q == pytest.approx([1000.0, 1200.0, 1400.0], abs=60.0)


def test_gaussian_layer_on_the_grid() -> None:
    # One layer of FWHM 1.2 km at 6.1 km on the 250 m grid: total conserved, centroid at the
    # centre, variance σ² + Δh²/12 (Sheppard's correction for binning).
    h = np.arange(4, 100) * 250.0
    edges = gen._bin_edges(np.arange(100) * 250.0)[4:]
    mass = gen._gaussian_layers(np.array([[6100.0]]), np.array([[1200.0]]), np.array([[2e-14]]),
                                edges)[0]
    sigma = 1200.0 / (2 * np.sqrt(2 * np.log(2)))
    assert mass.sum() == pytest.approx(2e-14, rel=1e-12)
    mean = (mass * h).sum() / mass.sum()
    var = (mass * (h - mean) ** 2).sum() / mass.sum()
    assert mean == pytest.approx(6100.0, abs=1.0)
    assert var == pytest.approx(sigma**2 + 250.0**2 / 12, rel=0.01)
    # A layer straddling the 1 km boundary keeps its whole J on the free-atmosphere bins.
    edge_layer = gen._gaussian_layers(np.array([[1000.0]]), np.array([[1600.0]]),
                                      np.array([[1e-14]]), edges)
    assert edge_layer.sum() == pytest.approx(1e-14, rel=1e-12)


def _within_night_series(sample: gen.ParanalSample, values: np.ndarray) -> list[np.ndarray]:
    nights = sample.profiles.meta["night"].to_numpy()
    return [values[nights == n] for n in np.unique(nights)]


def test_drifts_are_smooth_in_time(default_sample: gen.ParanalSample) -> None:
    # Successive profiles (a few minutes apart) differ far less than a night's spread: the
    # altitudes and strengths drift, they do not jump.
    layers = default_sample.layers
    for values in (layers.heights_m, np.log(layers.fraction)):
        steps, spread = [], []
        for s in _within_night_series(default_sample, values):
            steps.append(np.diff(s, axis=0))
            spread.append(s - s.mean(axis=0))
        step_rms = np.sqrt(np.mean(np.concatenate(steps) ** 2, axis=0))
        spread_rms = np.sqrt(np.mean(np.concatenate(spread) ** 2, axis=0))
        assert np.all(step_rms < 0.35 * spread_rms)
        # Lag-1 autocorrelation within nights: strongly positive.
        x = np.concatenate([s[:-1] - s.mean(0) for s in _within_night_series(default_sample,
                                                                               values)])
        y = np.concatenate([s[1:] - s.mean(0) for s in _within_night_series(default_sample,
                                                                              values)])
        rho = (x * y).sum(0) / np.sqrt((x * x).sum(0) * (y * y).sum(0))
        assert np.all(rho > 0.85)


def test_nights_differ(default_sample: gen.ParanalSample) -> None:
    # Nightly variation: night means of ln Σ J explain a sizeable share of its variance
    # (the model puts half of it between nights).
    ln_j = np.log(default_sample.profiles.cn2dh.sum(axis=1))
    nights = default_sample.profiles.meta["night"].to_numpy()
    means = {n: ln_j[nights == n].mean() for n in np.unique(nights)}
    between = np.var([means[n] for n in nights])
    assert 0.25 < between / np.var(ln_j) < 0.8


def test_weak_layer_correlations_and_variety(default_sample: gen.ParanalSample) -> None:
    frac = default_sample.layers.fraction
    ps = default_sample.profiles
    off = ~np.eye(5, dtype=bool)
    # As fractions of Σ J the layers share the free-atmosphere factor (1 - ground fraction);
    # as fractions of the free atmosphere they are nearly independent.
    assert np.all(np.abs(spearmanr(frac).statistic[off]) < 0.5)
    free = 1.0 - prof.ground_fraction(ps.cn2dh, ps.heights_m)
    assert np.all(np.abs(spearmanr(frac / free[:, None]).statistic[off]) < 0.35)
    # ... and with the layers' own ln-strengths only weakly tied (TipTop's R_p: -0.07 to 0.24)
    assert np.all(np.abs(spearmanr(np.log(frac)).statistic[off]) < 0.5)
    # Per-profile variety: in some profiles one thin layer carries most of the free
    # atmosphere, in others the turbulence is spread out (what makes tomographic error differ
    # between profiles of equal r0).
    top = frac.max(axis=1) / (frac.sum(axis=1) / (1 - default_sample.layers.background_fraction))
    assert np.percentile(top, 5) < 0.25
    assert np.percentile(top, 95) > 0.6


def test_winds_have_a_jet_and_give_tau0(default_sample: gen.ParanalSample) -> None:
    ps = default_sample.profiles
    v = ps.wind_speed_m_s
    assert v is not None and np.all(np.isfinite(v)) and np.all(v > 0)
    peak = ps.heights_m[np.argmax(v, axis=1)]
    assert 9000.0 < np.median(peak) < 15000.0
    assert np.median(v[:, 0]) == pytest.approx(gen.WIND_GROUND_MEDIAN_M_S, rel=0.3)
    tau = ps.parameters()["tau0_ms"]
    assert tau.notna().all()


def test_custom_grid() -> None:
    h = np.arange(50) * 500.0
    ps = generate_paranal(n_nights=20, n_profiles=2000, seed=3, heights_m=h)
    assert ps.cn2dh.shape == (2000, 50)
    f1 = prof.ground_fraction(ps.cn2dh, h)
    assert np.median(f1) == pytest.approx(0.625, abs=0.08)
    assert np.median(prof.r0_from_cn2dh(ps.cn2dh)) == pytest.approx(0.157, rel=0.1)


@pytest.mark.slow
def test_thin_layers_give_low_error_spread_turbulence_high() -> None:
    # The physics the product shows (Farley et al. 2019): at equal r0, and beyond what θ0
    # explains, profiles whose free atmosphere sits in few thin layers have lower tomographic
    # error than those where it is spread out. Measured with the real engine at Θ = 2'.
    from tomoscope.fourier import tomographic_error

    ps = paranal_sample(n_nights=40, profiles_per_night=5, seed=3).profiles
    h = ps.heights_m
    j = ps.cn2dh / ps.cn2dh.sum(axis=1, keepdims=True) * prof.cn2dh_total_from_r0(0.157)
    tomo = tomographic_error(h, j, asterisms_arcmin=np.array([2.0])).tomography_nm[:, 0]
    free = j[:, h >= 1000.0]
    n_eff = free.sum(axis=1) ** 2 / (free**2).sum(axis=1)  # participation ratio: layers in use
    log_theta0 = np.log(prof.theta0_arcsec(j, h))
    design = np.column_stack([np.ones_like(log_theta0), log_theta0])
    coef = np.linalg.lstsq(design, np.log(tomo), rcond=None)[0]
    residual = np.log(tomo) - design @ coef
    assert spearmanr(tomo, n_eff).statistic > 0.4
    assert spearmanr(residual, n_eff).statistic > 0.2


# --- Joint structure, measured from the profiles (DESIGN.md section 4) ---------------------------

ESO_Q4_OVER_Q1 = {"free-atmosphere J": 2.81, "J above 10 km": 1.42, "total": 4.34}
"""ESO-258292 (data/eso35.json): Q4/Q1 of the free-atmosphere J, of J above 10 km and of Σ J."""


def _quartile_means(ps: object) -> tuple[np.ndarray, np.ndarray]:
    """Mean profile of each seeing quartile, straight from the profiles, and the altitudes."""
    from tomoscope.atmosphere.calibration import seeing_quartile_bins

    bins = seeing_quartile_bins(ps)  # type: ignore[arg-type]
    j = ps.cn2dh  # type: ignore[attr-defined]
    return np.stack([j[bins == k].mean(axis=0) for k in range(4)]), ps.heights_m  # type: ignore


@pytest.mark.parametrize("which", ["model", "default"])
def test_seeing_quartiles_have_paranals_structure(which: str, model_sample: gen.ParanalSample,
                                                  default_sample: gen.ParanalSample) -> None:
    ps = (model_sample if which == "model" else default_sample).profiles
    means, h = _quartile_means(ps)
    f1 = prof.ground_fraction(means, h, 1000.0)
    # Bad seeing is mostly a strong ground layer: the share below 1 km rises with seeing.
    assert np.all(np.diff(f1) > 0)
    assert f1[3] - f1[0] > 0.1
    free = means[:, h >= 1000.0].sum(axis=1)
    high = means[:, h >= 10000.0].sum(axis=1)
    total = means.sum(axis=1)
    tol = 0.15 if which == "model" else 0.25
    assert free[3] / free[0] == pytest.approx(ESO_Q4_OVER_Q1["free-atmosphere J"], rel=tol)
    assert total[3] / total[0] == pytest.approx(ESO_Q4_OVER_Q1["total"], rel=tol)
    # The turbulence above 10 km grows at most about 2x from Q1 to Q4, less than the free
    # atmosphere as a whole.
    assert 1.0 < high[3] / high[0] < 2.0
    assert high[3] / high[0] < free[3] / free[0]


@pytest.mark.parametrize("which", ["model", "default"])
def test_ground_layer_varies_more_than_free_atmosphere(
        which: str, model_sample: gen.ParanalSample, default_sample: gen.ParanalSample) -> None:
    ps = (model_sample if which == "model" else default_sample).profiles
    h, j = ps.heights_m, ps.cn2dh
    ln_gl = np.log(j[:, h < 1000.0].sum(axis=1))
    ln_fa = np.log(j[:, h >= 1000.0].sum(axis=1))
    assert ln_gl.std() > 1.1 * ln_fa.std()
    # ... and the two are nearly independent (correlation of their logs small)
    assert abs(np.corrcoef(ln_gl, ln_fa)[0, 1]) < 0.25


@pytest.mark.parametrize("which", ["model", "default"])
def test_theta0_has_no_long_tail(which: str, model_sample: gen.ParanalSample,
                                 default_sample: gen.ParanalSample) -> None:
    ps = (model_sample if which == "model" else default_sample).profiles
    p5, p25, p50, p75, p95 = np.percentile(ps.parameters()["theta0_arcsec"], [5, 25, 50, 75, 95])
    assert p95 < 4.0
    assert p75 < 3.0
    assert 1.0 < p5 < p25 < p50
    # no more than a few per cent of the profiles above 4"
    assert (ps.parameters()["theta0_arcsec"] > 4.0).mean() < 0.05


def test_f1_percentiles_from_the_profiles(model_sample: gen.ParanalSample) -> None:
    ps = model_sample.profiles
    f1 = prof.ground_fraction(ps.cn2dh, ps.heights_m, 1000.0)
    p1, p50, p99 = np.percentile(f1, [1, 50, 99])
    assert p50 == pytest.approx(0.625, abs=0.015)
    assert p1 == pytest.approx(0.13, abs=0.02)
    assert p99 == pytest.approx(0.94, abs=0.01)
    assert np.median(prof.r0_from_cn2dh(ps.cn2dh)) == pytest.approx(0.157, rel=0.03)


def test_fa_median_solves_the_total_median() -> None:
    # J_FA_MEDIAN is solved by quadrature; a large independent Monte-Carlo draw of the two
    # log-normals gives the same median Σ J.
    rng = np.random.default_rng(0)
    zg = rng.standard_normal(2_000_000)
    zf = gen.RHO_GL_FA * zg + np.sqrt(1 - gen.RHO_GL_FA**2) * rng.standard_normal(zg.size)
    total = (gen.J_GL_MEDIAN * np.exp(gen.LN_J_GL_SIGMA * zg)
             + gen.J_FA_MEDIAN * np.exp(gen.LN_J_FA_SIGMA * zf))
    assert np.median(total) == pytest.approx(gen.J_TOTAL_MEDIAN, rel=2e-3)
    # and logit f1 has the spread that puts f1's 1st/99th percentiles at 0.14 / 0.945
    sd = np.sqrt(gen.LN_J_GL_SIGMA**2 + gen.LN_J_FA_SIGMA**2
                 - 2 * gen.RHO_GL_FA * gen.LN_J_GL_SIGMA * gen.LN_J_FA_SIGMA)
    assert sd == pytest.approx(gen.F1_LOGIT_SIGMA, rel=1e-12)


@pytest.mark.slow
def test_error_is_not_a_function_of_theta0_alone() -> None:
    # Profiles whose r0 and θ0 both lie within ±3 % of the medians still differ by tens of per
    # cent in tomographic error (Farley et al. 2019, §4.3): the layering decides. Only those
    # profiles go through the engine.
    from tomoscope.fourier import tomographic_error

    ps = paranal_sample(n_nights=400, profiles_per_night=20, seed=21).profiles
    par = ps.parameters()
    r0, th = par["r0_m"].to_numpy(), par["theta0_arcsec"].to_numpy()
    near = ((np.abs(r0 / np.median(r0) - 1) <= 0.03) & (np.abs(th / np.median(th) - 1) <= 0.03))
    assert near.sum() >= 30
    e = tomographic_error(ps.heights_m, ps.cn2dh[near], asterisms_arcmin=np.array([2.0]))
    e2 = e.total_nm[:, 0]
    assert (e2.max() - e2.min()) / np.median(e2) > 0.25
    assert e2.std() / e2.mean() > 0.05
