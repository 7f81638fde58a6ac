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
from tomoscope.atmosphere import layers as layer_model
from tomoscope.atmosphere import profile as prof
from tomoscope.atmosphere.generator import LAYER_WINDOWS_M, generate_paranal, paranal_sample
from tomoscope.atmosphere.nights import Latent
from tomoscope.atmosphere.paranal_report import (
    CalibrationRow,
    calibration_report,
    format_calibration_report,
)

# (quantity prefix) -> (kind, tolerance): "rel" relative to the target, "abs" absolute. Only the
# targets the generator is fitted to are asserted; TipTop's per-profile ground fraction and
# background share conflict with Osborn et al. (2018)'s median profile, which comes first, and
# are reported only (docs/generator.md).
MODEL_TOLERANCE = {
    "median r0": ("rel", 0.01),
    "median seeing": ("rel", 0.03),
    "median theta0": ("rel", 0.02),
    "median tau0": ("rel", 0.02),
    "below 0.6 km: median profile": ("abs", 0.01),
    "below 2 km: median profile": ("abs", 0.05),  # not fitted: BG_SCALE_HEIGHT_MEDIAN_M
    "share of the below-1-km": ("abs", 0.02),
    "median altitude": ("rel", 0.04),
    "median strength": ("rel", 0.05),
    "95th pct strength": ("rel", 0.05),
}
DEFAULT_DB_TOLERANCE = {
    "median r0": ("rel", 0.03),
    "median seeing": ("rel", 0.03),
    "median theta0": ("rel", 0.07),
    "median tau0": ("rel", 0.10),
    "below 0.6 km: median profile": ("abs", 0.04),
    "below 2 km: median profile": ("abs", 0.05),
    "share of the below-1-km": ("abs", 0.03),
    "median altitude": ("rel", 0.08),
    "median strength": ("rel", 0.45),
    "95th pct strength": ("rel", 0.35),
}
def _out_of_reach() -> set[str]:
    """The 95th-percentile rows of the layers whose σ the fit left at a bound (target out of
    the model's reach: reported, not asserted)."""
    from tomoscope.atmosphere import calibration as cal

    lo, hi = cal.SIGMA_RANGE
    return {f"layer {i + 1} " for i, s in enumerate(gen.LAYER_LOGW_SIGMA) if not lo < s < hi}


N_ASSERTED = 22 - len(_out_of_reach())
"""4 medians, 2 median-profile shares, the lowest-bin share, 5 x 3 layer rows, less the
95th percentiles out of reach."""


@pytest.fixture(scope="module")
def default_sample() -> gen.ParanalSample:
    return paranal_sample()


@pytest.fixture(scope="module")
def model_sample() -> gen.ParanalSample:
    # the calibration sample of tools/calibrate.py: many short nights
    from tomoscope.atmosphere import calibration as cal

    return paranal_sample(n_nights=cal.CAL_NIGHTS, profiles_per_night=cal.CAL_PROFILES_PER_NIGHT,
                          seed=cal.CAL_SEED)


def _check(rows: list[CalibrationRow], tol: dict[str, tuple[str, float]]) -> list[str]:
    bad = []
    checked = 0
    for r in rows:
        rule = next((v for k, v in tol.items() if k in r.quantity), None)
        if r.target is None or rule is None:
            continue
        if "95th pct" in r.quantity and any(r.quantity.startswith(x) for x in _out_of_reach()):
            continue
        checked += 1
        kind, t = rule
        dev = abs(r.generated - r.target) / (r.target if kind == "rel" else 1.0)
        if dev > t:
            bad.append(f"{r.quantity}: {r.generated:.4g} vs {r.target} ({kind} dev {dev:.3f})")
    assert checked == N_ASSERTED
    return bad


def test_model_is_calibrated(model_sample: gen.ParanalSample) -> None:
    rows = calibration_report(model_sample.profiles, model_sample.layers)
    assert _check(rows, MODEL_TOLERANCE) == []


def test_shipped_constants_are_the_calibration_output(model_sample: gen.ParanalSample) -> None:
    # tools/calibrate.py iterates calibration.calibration_step from the shipped constants and
    # stops at the first constants whose calibration sample meets every target: the shipped
    # ones do (no step taken), on the same sample the fit uses.
    from tomoscope.atmosphere import calibration as cal

    stats = cal.sample_statistics(model_sample)
    assert max(cal.misfits(gen.FITTED, stats).values()) <= 1.0
    # the closed-form and quadrature parts
    assert gen.J_TOTAL_MEDIAN == pytest.approx(float(prof.cn2dh_total_from_r0(0.157)), rel=1e-15)
    eso = cal.eso_quartile_targets()
    sg, sf = cal.fit_spreads(gen.F1_MEDIAN, gen.RHO_GL_FA, eso.total_ratio, eso.free_ratio)
    assert (gen.LN_J_GL_SIGMA, gen.LN_J_FA_SIGMA) == pytest.approx((sg, sf), rel=2e-3)


def test_default_database_is_calibrated(default_sample: gen.ParanalSample) -> None:
    rows = calibration_report(default_sample.profiles, default_sample.layers)
    assert _check(rows, DEFAULT_DB_TOLERANCE) == []


def test_report_without_layers_and_formatting(default_sample: gen.ParanalSample) -> None:
    rows = calibration_report(default_sample.profiles)
    names = [r.quantity for r in rows]
    assert not any("layer" in n and "km):" in n for n in names)
    assert "fraction below 0.6 km: mean profile" in names
    assert "fraction below 2 km: median profile" in names
    # The report recomputes from the profiles: its fraction below 1 km is the data's.
    f1 = prof.ground_fraction(default_sample.profiles.cn2dh, default_sample.profiles.heights_m)
    row = next(r for r in rows if r.quantity == "fraction below 1 km: per-profile median")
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
    assert (ps.meta["source"] == "synthetic-paranal v3").all()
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
    win = layers.lives.window[layers.pair_layer]
    lo, hi = np.asarray(LAYER_WINDOWS_M).T
    assert np.all((layers.pair_height_m >= lo[win]) & (layers.pair_height_m <= hi[win]))
    live = np.isfinite(layers.fwhm_m)
    assert np.array_equal(live, layers.fraction > 0)
    assert np.all((layers.fwhm_m[live] >= 800.0) & (layers.fwhm_m[live] <= 1600.0))


def test_gaussian_layer_on_the_grid() -> None:
    # One layer of FWHM 1.2 km at 6.1 km on the 250 m grid: total conserved, centroid at the
    # centre, variance σ² + Δh²/12 (Sheppard's correction for binning).
    h = np.arange(4, 100) * 250.0
    edges = layer_model.bin_edges(np.arange(100) * 250.0)[4:]
    mass = layer_model.gaussian_layers(np.array([[6100.0]]), np.array([[1200.0]]),
                                       np.array([[2e-14]]), edges)[0]
    sigma = 1200.0 / (2 * np.sqrt(2 * np.log(2)))
    assert mass.sum() == pytest.approx(2e-14, rel=1e-12)
    mean = (mass * h).sum() / mass.sum()
    var = (mass * (h - mean) ** 2).sum() / mass.sum()
    assert mean == pytest.approx(6100.0, abs=1.0)
    assert var == pytest.approx(sigma**2 + 250.0**2 / 12, rel=0.01)
    # A layer straddling the 1 km boundary keeps its whole J on the free-atmosphere bins.
    edge_layer = layer_model.gaussian_layers(np.array([[1000.0]]), np.array([[1600.0]]),
                                             np.array([[1e-14]]), edges)
    assert edge_layer.sum() == pytest.approx(1e-14, rel=1e-12)


def _within_night_series(sample: gen.ParanalSample, values: np.ndarray) -> list[np.ndarray]:
    nights = sample.profiles.meta["night"].to_numpy()
    return [values[nights == n] for n in np.unique(nights)]


def _life_tracks(sample: gen.ParanalSample, min_peak: float) -> list[np.ndarray]:
    """Profile rows of each layer born and dissipated within the observed part of its night
    whose peak strength reaches ``min_peak`` of Σ J (rows in time order)."""
    layers = sample.layers
    lives = layers.lives
    order = np.argsort(layers.pair_layer, kind="stable")
    e_sorted = layers.pair_layer[order]
    cuts = np.flatnonzero(np.r_[True, e_sorted[1:] != e_sorted[:-1], True])
    nights = sample.profiles.meta["night"].to_numpy()
    first = {n: np.flatnonzero(nights == n)[[0, -1]] for n in np.unique(nights)}
    out = []
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        pairs = order[a:b]
        rows = layers.pair_profile[pairs]
        lo, hi = first[nights[rows[0]]]
        inside = lives.birth_s[e_sorted[a]] > 0 and rows[0] > lo and rows[-1] < hi
        if inside and layers.pair_fraction[pairs].max() >= min_peak and rows.size >= 10:
            out.append(pairs)
    return out


def test_layers_form_drift_and_dissipate(default_sample: gen.ParanalSample) -> None:
    # Layers born and gone within a night: weak at both ends of their life, strong in between
    # (the composition of the free atmosphere can keep a dominant layer strong to the end of its
    # life: a few per cent of the lives), and seen in the profiles themselves (the J within
    # 500 m of the layer's altitude at its peak is typically several times that at the same
    # altitude when it formed); they drift by a few hundred metres over their life, in steps far
    # smaller than a bin from one profile to the next.
    ps, layers = default_sample.profiles, default_sample.layers
    tracks = _life_tracks(default_sample, 0.05)
    assert len(tracks) >= 100
    h = ps.heights_m
    ends, seen, drift, step = [], [], [], []
    for pairs in tracks:
        f = layers.pair_fraction[pairs]
        alt = layers.pair_height_m[pairs]
        rows = layers.pair_profile[pairs]
        k = int(np.argmax(f))
        ends.append(max(f[0], f[-1]) / f[k])
        band = np.abs(h - alt[k]) <= 500.0
        seen.append(ps.cn2dh[rows[k], band].sum() / ps.cn2dh[rows[0], band].sum())
        drift.append(np.ptp(alt))
        step.append(np.abs(np.diff(alt)).max())
    assert np.mean(np.asarray(ends) < 0.25) > 0.9
    assert np.median(seen) > 2.0
    assert np.median(drift) > 150.0
    assert np.percentile(step, 95) < 250.0


def test_number_of_layers_varies(default_sample: gen.ParanalSample) -> None:
    # The number of layers carrying >= 1 % of Σ J varies within nights and between them, and so
    # does the number of layers a night sees (Poisson births: its variance about its mean).
    layers = default_sample.layers
    nights = default_sample.profiles.meta["night"].to_numpy()
    distinct = [np.unique(layers.n_layers[nights == n]).size for n in np.unique(nights)]
    assert np.mean(np.asarray(distinct) >= 3) > 0.9
    assert np.ptp(layers.n_layers) >= 4
    strong = layers.pair_fraction >= layer_model.LAYER_VISIBLE_FRACTION
    per_night = np.bincount(layers.lives.night[np.unique(layers.pair_layer[strong])],
                            minlength=83)
    assert per_night.std() > 0.5 * np.sqrt(per_night.mean())
    # A window is empty where no layer lives: P = exp(-occupancy) (Poisson), measured.
    empty = (layers.fraction == 0).mean()
    assert empty == pytest.approx(np.exp(-layer_model.LAYER_OCCUPANCY), abs=0.05)


def _increment_var(values: np.ndarray, night_idx: np.ndarray) -> float:
    same = night_idx[1:] == night_idx[:-1]
    return float(np.mean(np.diff(values)[same] ** 2))


def test_ground_layer_has_a_fast_component(default_sample: gen.ParanalSample) -> None:
    # From one profile to the next (a few minutes) the ground layer changes more than the free
    # atmosphere: the mean squared step of its standardised log matches the latent model's
    # closed form 2 Σ_k share_k (1 - exp(-Δt/τ_k)) for its slow and fast parts, and exceeds the
    # free atmosphere's.
    ps = default_sample.profiles
    h, j = ps.heights_m, ps.cn2dh
    nights = ps.meta["night"].to_numpy()
    idx = np.unique(nights, return_inverse=True)[1]
    t = ps.meta["time"].str.rstrip("Z").astype("datetime64[s]").to_numpy().astype(float)
    dt = np.diff(t)[idx[1:] == idx[:-1]]
    c = gen.FITTED
    zg = np.log(j[:, h < 1000.0].sum(axis=1) / c.j_gl_median) / c.ln_j_gl_sigma
    zf = np.log(j[:, h >= 1000.0].sum(axis=1) / c.j_fa_median) / c.ln_j_fa_sigma
    lat = {x.name: x for x in gen._LATENTS}
    slow, fast, free = lat["ln_jg"], lat["ln_jg_fast"], lat["ln_jf"]

    def ou(x: Latent) -> np.ndarray:
        return 2.0 * (1.0 - x.night_share) * (1.0 - np.exp(-dt / x.tau_s))

    phi = gen.GL_FAST_SHARE
    tie2 = gen.RHO_GL_FA**2 / (1.0 - phi)
    expect_g = np.mean((1.0 - phi) * ou(slow) + phi * ou(fast))
    expect_f = np.mean(tie2 * ou(slow) + (1.0 - tie2) * ou(free))
    assert _increment_var(zg, idx) == pytest.approx(expect_g, rel=0.1)
    assert _increment_var(zf, idx) == pytest.approx(expect_f, rel=0.15)
    assert _increment_var(zg * c.ln_j_gl_sigma, idx) > 3.0 * _increment_var(
        zf * c.ln_j_fa_sigma, idx)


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
    # As fractions of Σ J the windows share the free-atmosphere factor (1 - ground fraction);
    # as fractions of the free atmosphere, windows of different parts are nearly independent
    # (TipTop's R_p: -0.07 to 0.24), windows of one part compete within its composition (-0.55
    # at most: docs/generator.md).
    assert np.all(np.abs(spearmanr(frac).statistic[off]) < 0.5)
    free = 1.0 - prof.ground_fraction(ps.cn2dh, ps.heights_m)
    rho = spearmanr(frac / free[:, None]).statistic
    upper = np.isin(np.arange(5), gen.UPPER_LAYERS)
    across = upper[:, None] != upper[None, :]
    assert np.all(np.abs(rho[across]) < 0.15)
    assert np.all(rho[off & ~across] > -0.6)
    # Per-profile variety: in some profiles one window carries most of the free atmosphere, in
    # others the turbulence is spread out (what makes tomographic error differ between
    # profiles of equal r0).
    top = frac.max(axis=1) / (frac.sum(axis=1) / (1 - default_sample.layers.background_fraction))
    assert np.percentile(top, 5) < 0.25
    assert np.percentile(top, 95) > 0.5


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
    assert np.median(f1) == pytest.approx(gen.F1_MEDIAN, abs=0.08)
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


# --- Joint structure, measured from the profiles (docs/generator.md) -------------------------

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
    # ESO-258292's trends, as ratios of the seeing-quartile mean profiles: the share below 1 km
    # rises with seeing, the free atmosphere grows 2-3.5x and J above 10 km 1.2-2x, less.
    ps = (model_sample if which == "model" else default_sample).profiles
    means, h = _quartile_means(ps)
    f1 = prof.ground_fraction(means, h, 1000.0)
    assert np.all(np.diff(f1) > 0)
    free = means[:, h >= 1000.0].sum(axis=1)
    high = means[:, h >= 10000.0].sum(axis=1)
    total = means.sum(axis=1)
    tol = 0.05 if which == "model" else 0.2
    assert total[3] / total[0] == pytest.approx(ESO_Q4_OVER_Q1["total"], rel=tol)
    assert 2.0 < free[3] / free[0] < 3.5
    assert 1.2 < high[3] / high[0] < 2.0
    assert high[3] / high[0] < free[3] / free[0]


@pytest.mark.parametrize("which", ["model", "default"])
def test_ground_layer_varies_more_and_brings_free_atmosphere(
        which: str, model_sample: gen.ParanalSample, default_sample: gen.ParanalSample) -> None:
    # The ground layer is the more variable part, and bad seeing brings a stronger free
    # atmosphere: the logs of the two are correlated by RHO_GL_FA (up to 83 nights' sampling).
    ps = (model_sample if which == "model" else default_sample).profiles
    h, j = ps.heights_m, ps.cn2dh
    ln_gl = np.log(j[:, h < 1000.0].sum(axis=1))
    ln_fa = np.log(j[:, h >= 1000.0].sum(axis=1))
    assert ln_gl.std() > 1.4 * ln_fa.std()
    tol = 0.03 if which == "model" else 0.15
    assert np.corrcoef(ln_gl, ln_fa)[0, 1] == pytest.approx(gen.RHO_GL_FA, abs=tol)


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


def test_fa_median_solves_the_total_median() -> None:
    # J_FA_MEDIAN is solved by quadrature; a large independent Monte-Carlo draw of the two
    # log-normals gives the same median Σ J, the one of r0 = 0.157 m.
    rng = np.random.default_rng(0)
    zg = rng.standard_normal(2_000_000)
    zf = gen.RHO_GL_FA * zg + np.sqrt(1 - gen.RHO_GL_FA**2) * rng.standard_normal(zg.size)
    total = (gen.J_GL_MEDIAN * np.exp(gen.LN_J_GL_SIGMA * zg)
             + gen.J_FA_MEDIAN * np.exp(gen.LN_J_FA_SIGMA * zf))
    assert np.median(total) == pytest.approx(gen.J_TOTAL_MEDIAN, rel=2e-3)
    assert prof.r0_from_cn2dh(gen.J_TOTAL_MEDIAN) == pytest.approx(0.157, rel=1e-12)
    # logit f1 = ln J_gl - ln J_fa is normal with the variance of the difference
    sd = np.std(np.log(gen.J_GL_MEDIAN / gen.J_FA_MEDIAN) + gen.LN_J_GL_SIGMA * zg
                - gen.LN_J_FA_SIGMA * zf)
    assert sd == pytest.approx(gen.F1_LOGIT_SIGMA, rel=2e-3)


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
