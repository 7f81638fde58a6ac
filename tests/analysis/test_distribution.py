import json

import numpy as np
import pytest

from tomoscope.analysis import distribution as dist


def test_lognormal_recovers_parameters():
    rng = np.random.default_rng(11)
    n, mu, sigma = 20_000, np.log(180.0), 0.35
    x = np.exp(mu + sigma * rng.standard_normal(n))
    fit = dist.lognormal_fit(x)
    # maximum-likelihood standard errors: sigma/sqrt(n) for mu, sigma/sqrt(2n) for sigma
    assert abs(fit.mu - mu) < 4 * sigma / np.sqrt(n)
    assert abs(fit.sigma - sigma) < 4 * sigma / np.sqrt(2 * n)
    assert fit.median_nm == pytest.approx(180.0, rel=4 * sigma / np.sqrt(n))
    assert fit.ks_statistic < 1.63 / np.sqrt(n)  # KS critical value at 1 %


def test_ks_rejects_a_bimodal_distribution():
    rng = np.random.default_rng(2)
    x = np.concatenate([rng.normal(100, 5, 5000), rng.normal(300, 5, 5000)])
    fit = dist.lognormal_fit(x)
    assert fit.ks_statistic > 0.1
    assert fit.ks_pvalue < 1e-6


def test_quartiles_of_known_set():
    np.testing.assert_allclose(dist.quartiles(np.arange(1.0, 102.0)), [26.0, 51.0, 76.0])


def test_bootstrap_matches_brute_force_resampling():
    rng = np.random.default_rng(5)
    x = rng.lognormal(5.0, 0.4, 400)
    fast = dist.bootstrap_percentile_ci(x, (25, 50, 75), n_boot=20_000, seed=1)
    idx = rng.integers(0, x.size, (20_000, x.size))
    boot = np.percentile(x[idx], [25, 50, 75], axis=1)
    brute = np.quantile(boot, [0.025, 0.975], axis=1).T
    width = brute[:, 1] - brute[:, 0]
    np.testing.assert_allclose(fast, brute, atol=0.08 * width.min())


def test_bootstrap_is_seeded_and_brackets_the_estimate():
    x = np.random.default_rng(0).lognormal(5.0, 0.3, 3000)
    a = dist.bootstrap_percentile_ci(x, seed=4)
    b = dist.bootstrap_percentile_ci(x, seed=4)
    np.testing.assert_array_equal(a, b)
    q = dist.quartiles(x)
    assert np.all(a[:, 0] < q) and np.all(q < a[:, 1])


def test_bootstrap_coverage_near_nominal():
    # 95 % intervals of the median of lognormal samples should contain the true median ~95 %
    rng = np.random.default_rng(8)
    hits = 0
    trials = 300
    for t in range(trials):
        x = rng.lognormal(0.0, 0.5, 200)
        lo, hi = dist.bootstrap_percentile_ci(x, [50], n_boot=500, seed=t)[0]
        hits += lo <= 1.0 <= hi
    assert 0.90 <= hits / trials <= 0.99


def test_histogram_options_and_density():
    x = np.random.default_rng(1).lognormal(5.0, 0.3, 5000)
    h = dist.histogram(x, bins=30)
    assert h.counts.sum() == x.size and h.edges.size == 31
    assert np.sum(h.density * np.diff(h.edges)) == pytest.approx(1.0)
    h2 = dist.histogram(x, bins=[0, 100, 200, 1000])
    assert h2.counts.tolist() == [np.sum(x < 100), np.sum((x >= 100) & (x < 200)),
                                  np.sum(x >= 200)]
    # the fitted pdf follows the empirical density (>= 1900 counts per bin: Poisson noise < 3 %)
    big = np.random.default_rng(4).lognormal(5.0, 0.3, 200_000)
    h3 = dist.histogram(big, bins=20, range_nm=(100, 250))
    np.testing.assert_allclose(h3.lognormal_density, h3.density, rtol=0.1)


def test_error_distribution_per_asterism_and_json():
    rng = np.random.default_rng(3)
    e = np.exp(rng.normal([4.5, 5.0, 5.5], 0.3, size=(2000, 3)))
    out = dist.error_distribution(e, [1, 2, 4], n_boot=200)
    assert [s.asterism_arcmin for s in out] == [1.0, 2.0, 4.0]
    np.testing.assert_allclose([s.lognormal.mu for s in out], [4.5, 5.0, 5.5], atol=0.05)
    json.dumps([s.to_dict() for s in out], allow_nan=False)


def test_bad_input_names_the_field():
    with pytest.raises(ValueError, match="errors_nm"):
        dist.lognormal_fit([1.0, np.nan])
    with pytest.raises(ValueError, match="strictly positive"):
        dist.lognormal_fit([1.0, 0.0, 2.0])
    with pytest.raises(ValueError, match="asterisms_arcmin"):
        dist.error_distribution(np.ones((5, 2)), [1, 2, 4])
    with pytest.raises(ValueError, match="level"):
        dist.bootstrap_percentile_ci([1.0, 2.0, 3.0], level=1.5)
