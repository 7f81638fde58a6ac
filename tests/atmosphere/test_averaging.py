import numpy as np
import pytest

from tomoscope.atmosphere.averaging import cumulative_mean_profiles, cumulative_median_profiles


def test_identical_profiles_are_unchanged():
    one = np.array([3e-13, 1e-14, 0.0, 4e-14])
    j = np.tile(one, (50, 1))
    np.testing.assert_allclose(cumulative_mean_profiles(j), j, rtol=1e-14)
    np.testing.assert_allclose(cumulative_median_profiles(j), j, rtol=1e-14)


def test_mean_and_median_by_hand():
    j = np.array([[1.0, 0.0, 3.0], [3.0, 2.0, 1.0], [2.0, 2.0, 2.0]]) * 1e-14
    np.testing.assert_allclose(cumulative_mean_profiles(j)[1], [2e-14, 1e-14, 2e-14])
    med = cumulative_median_profiles(j, reference_total_cn2dh=1.0)
    # first: the first profile's shape; third: median of shapes (1/4,0,3/4), (1/2,1/3,1/6), 1/3s
    np.testing.assert_allclose(med[0], [0.25, 0.0, 0.75])
    m3 = np.array([1 / 3, 1 / 3, 1 / 3])
    np.testing.assert_allclose(med[2], m3 / m3.sum())
    np.testing.assert_allclose(med.sum(axis=1), 1.0)


def test_median_scaled_to_reference_by_default():
    rng = np.random.default_rng(0)
    j = rng.lognormal(-32, 1, (20, 10))
    med = cumulative_median_profiles(j)
    np.testing.assert_allclose(med.sum(axis=1), np.median(j.sum(axis=1)), rtol=1e-12)


def test_bad_input():
    with pytest.raises(ValueError, match="cn2dh"):
        cumulative_mean_profiles(np.ones(4))
    with pytest.raises(ValueError, match="reference_total_cn2dh"):
        cumulative_median_profiles(np.ones((2, 3)), reference_total_cn2dh=-1.0)
