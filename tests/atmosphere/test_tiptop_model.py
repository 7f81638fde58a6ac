"""TipTop's parametric Stereo-SCIDAR model: the port against profiles computed by TipTop itself.

``data/tiptop_generateProfile.json`` holds profiles from astro-tiptop 1.6.0's own
``tiptop.atmoProfile.generateProfile`` (run with ``layerHeights=None`` and
``numpy.random.default_rng(seed)``): an independent reference for the port.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tomoscope.atmosphere import profile as prof
from tomoscope.atmosphere import tiptop_model as tt

REFERENCE = json.loads((Path(__file__).parent / "data" / "tiptop_generateProfile.json")
                       .read_text(encoding="utf-8"))


@pytest.mark.parametrize("case", REFERENCE["cases"], ids=lambda c: f"seed{c['seed']}")
def test_port_matches_tiptop(case: dict) -> None:
    rng = None if case["seed"] is None else np.random.default_rng(case["seed"])
    w, info = tt.generate_profile(case["r0_m"], case["theta0_arcsec"], case["gl_fraction"],
                                  rng=rng)
    np.testing.assert_allclose(w, case["weights"], rtol=1e-10, atol=1e-15)
    assert info["gl_fraction"] == pytest.approx(case["solved_gl_fraction"], rel=1e-10)


def test_requested_theta0_and_f_are_met() -> None:
    m = tt.model()
    rng = np.random.default_rng(7)
    for r0, th, f in ((0.157, 2.1, None), (0.10, 1.7, 0.7), (0.2, 2.6, None)):
        w, info = tt.generate_profile(r0, th, f, rng=rng)
        assert w.sum() == pytest.approx(1.0, rel=1e-12) and np.all(w >= 0)
        j = w * prof.cn2dh_total_from_r0(r0)
        # θ0 of the profile (the exact (2.91 k² Σ J h^5/3)^(-3/5)) is the requested one to the
        # 0.13 % by which TipTop's 0.314 r0 / h̄ rounds (2.91 / 0.423)^(-3/5) = 0.3144
        assert float(prof.theta0_arcsec(j, m.grid)) == pytest.approx(th * 0.31441 / 0.314,
                                                                     rel=1e-4)
        got_f = float(prof.ground_fraction(j, m.grid, 1000.0 + 1e-6))
        assert got_f == pytest.approx(info["gl_fraction"], rel=1e-9)
        if f is not None:
            assert got_f == pytest.approx(f, rel=1e-9)
    with pytest.raises(tt.UnreachableError, match="gl_fraction"):
        tt.generate_profile(0.157, 2.0, 0.01)


def test_database_from_the_model() -> None:
    s = tt.tiptop_sample(n_nights=20, profiles_per_night=40, seed=5)
    ps = s.profiles
    assert ps.cn2dh.shape == (800, 100)
    par = ps.parameters()
    # every profile has exactly the (r0, θ0) fed to the model
    np.testing.assert_allclose(par["r0_m"], s.r0_m, rtol=1e-9)
    np.testing.assert_allclose(par["theta0_arcsec"], s.theta0_arcsec * 0.31441 / 0.314,
                               rtol=1e-4)
    assert np.median(s.r0_m) == pytest.approx(tt.R0_MEDIAN_M, rel=0.1)
    assert np.percentile(par["theta0_arcsec"], 95) < 4.0
    assert (ps.meta["source"] == tt.SOURCE_LABEL).all()
    again = tt.generate_tiptop(n_nights=20, profiles_per_night=40, seed=5)
    assert np.array_equal(again.cn2dh, ps.cn2dh)
    with pytest.raises(ValueError, match="heights_m"):
        tt.generate_tiptop(n_nights=1, n_profiles=2, heights_m=np.arange(50) * 500.0)


def test_joint_law_constants_are_the_calibration_output() -> None:
    # tools/calibrate.py derives the (r0, θ0) law fed to the model from its published targets:
    # the shipped constants are its output (to their printed digits).
    from tomoscope.atmosphere.calibration import tiptop_constants

    for name, value in tiptop_constants().items():
        assert getattr(tt, name) == pytest.approx(value, rel=5e-4), name
    # an independent check of the closed form for σ: a log-normal Σ J with σ = LN_R0_SIGMA / 0.6
    # has ESO's Q4/Q1 ratio of the quartile-mean Σ J, (0.234 / 0.097)^(5/3)
    x = np.exp(tt.LN_R0_SIGMA / 0.6 * np.random.default_rng(3).standard_normal(2_000_000))
    q1, q3 = np.percentile(x, [25, 75])
    assert x[x >= q3].mean() / x[x <= q1].mean() == pytest.approx((0.234 / 0.097) ** (5 / 3),
                                                                  rel=0.01)
