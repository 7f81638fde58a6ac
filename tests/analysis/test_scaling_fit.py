"""The paper's scaling fit (σ0² fixed at Θ = 0) against exact power laws and a saturating error."""

import numpy as np
import pytest

from tomoscope.analysis.scaling import paper_scaling_fit


def test_paper_fit_recovers_an_exact_power_law_and_fixes_sigma0_at_zero():
    theta = np.linspace(0.0, 4.0, 17)
    var = 3000.0 * theta**1.7 + 1300.0
    fit = paper_scaling_fit(theta, np.sqrt(var)[None, :])
    assert fit.sigma0_nm2[0] == pytest.approx(1300.0, rel=1e-12)  # the Θ = 0 value, not fitted
    assert fit.alpha[0] == pytest.approx(3000.0, rel=1e-5)
    assert fit.beta[0] == pytest.approx(1.7, rel=1e-5)
    assert fit.misfit[0] < 1e-6 and not fit.fails[0]
    np.testing.assert_allclose(fit.model_nm(theta)[0], np.sqrt(var), rtol=1e-5)


def test_paper_fit_flags_a_profile_the_model_does_not_describe():
    """An error that saturates beyond 1′ is no power law: the misfit is a large share of σ²(4′)."""
    theta = np.linspace(0.0, 4.0, 17)
    var = 1000.0 + 20_000.0 * np.minimum(theta, 1.0) ** 2
    fit = paper_scaling_fit(theta, np.sqrt(var))
    assert fit.misfit[0] > 0.05 and fit.fails[0]


def test_paper_fit_needs_theta_zero():
    with pytest.raises(ValueError, match="Θ = 0"):
        paper_scaling_fit([1.0, 2.0, 4.0], [[10.0, 20.0, 30.0]])
