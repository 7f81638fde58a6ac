"""The shipped default database is what the generator and the engine give today.

A sample of it is regenerated from :func:`generate_paranal` and the engine and compared with the
file, so the file cannot silently go stale when either changes.
"""

from __future__ import annotations

import numpy as np
import pytest

from tomoscope.atmosphere.reference import reference_profile
from tomoscope.database.store import default_database_path, load_database, read_header
from tomoscope.fourier import ENGINE_VERSION, SystemConfig, tomographic_error

SAMPLE = 50
# The engine is deterministic; across CPUs only the last bits of a sum may differ.
RTOL = 1e-9
# A regenerated profile equals the shipped one to this relative tolerance (see the test).
PROFILE_RTOL = 1e-12


@pytest.fixture(scope="module")
def default_db():
    path = default_database_path()
    if not path.exists():
        pytest.fail(f"{path} is missing: the package ships it (tomoscope build default "
                    f"--out {path} makes it again)")
    header = read_header(path)
    assert header["engine_version"] == ENGINE_VERSION, (
        f"{path} was built by engine {header['engine_version']}, this is {ENGINE_VERSION}: "
        f"rebuild it with 'tomoscope build default --out {path}'")
    return load_database(path)


def test_default_database_contents(default_db) -> None:
    assert len(default_db) == 10691
    assert default_db.profiles.meta["night"].nunique() == 83
    np.testing.assert_array_equal(default_db.profiles.heights_m, np.arange(100) * 250.0)
    assert default_db.asterisms_arcmin.tolist() == [1.0, 2.0, 4.0]
    assert default_db.system == SystemConfig()
    kinds = {c.kind for c in default_db.comparisons}
    assert {"eso35", "category", "cluster-mean", "cluster-medoid"} <= kinds
    assert np.isfinite(default_db.errors.total_nm).all()


def test_profiles_regenerate_exactly(default_db) -> None:
    from tomoscope.atmosphere import generator

    inputs = default_db.info["build"]["inputs"]
    assert inputs["profiles"] == "default"
    assert inputs["generator_version"] == generator.GENERATOR_VERSION
    fresh = generator.generate_paranal(seed=inputs["seed"])
    # The draws are the same; numpy's vectorised exp/log may differ in the last bits between
    # releases and CPUs (8e-14 relative seen between numpy 2.3 and 2.4), so the layers are compared
    # to 1e-12 relative: far below any physical difference, far above rounding.
    np.testing.assert_allclose(fresh.cn2dh, default_db.profiles.cn2dh, rtol=PROFILE_RTOL, atol=0)
    assert fresh.ids.tolist() == default_db.profiles.ids.tolist()
    assert fresh.meta["time"].tolist() == default_db.profiles.meta["time"].tolist()
    assert fresh.meta["night"].tolist() == default_db.profiles.meta["night"].tolist()
    params = fresh.parameters()
    for c in params.columns:
        np.testing.assert_allclose(default_db.parameters[c], params[c], rtol=PROFILE_RTOL,
                                   equal_nan=True, err_msg=c)


def test_errors_of_a_random_sample_regenerate(default_db) -> None:
    rng = np.random.default_rng(20190213)  # a fixed sample: a failure can be reproduced
    rows = np.sort(rng.choice(len(default_db), SAMPLE, replace=False))
    fresh = tomographic_error(default_db.profiles.heights_m, default_db.profiles.cn2dh[rows],
                              default_db.system, default_db.asterisms_arcmin)
    for k in ("total_nm", "tomography_nm", "noise_nm"):
        np.testing.assert_allclose(getattr(default_db.errors, k)[rows], getattr(fresh, k),
                                   rtol=RTOL, err_msg=f"{k}, rows {rows.tolist()}")


def test_eso35_comparison_errors_regenerate(default_db) -> None:
    for c in default_db.comparisons:
        if c.kind != "eso35":
            continue
        ref = reference_profile(c.name)
        np.testing.assert_array_equal(c.cn2dh, ref.cn2dh)
        fresh = tomographic_error(ref.heights_m, ref.cn2dh, default_db.system,
                                  default_db.asterisms_arcmin)
        np.testing.assert_allclose(c.errors.total_nm[0], fresh.total_nm, rtol=RTOL)


def test_error_is_decided_by_shape_not_theta0(default_db) -> None:
    # The shipped database shows what the product exists to show: profiles of near-equal r0 and
    # θ0 (both within ±2 % of the medians) differ by tens of per cent in tomographic error, and
    # θ0 alone does not fix the error.
    from tomoscope.atmosphere.calibration import error_structure

    s = error_structure(default_db.profiles, default_db.errors.total_nm,
                        default_db.asterisms_arcmin, asterism_arcmin=2.0, tolerance=0.02)
    spread = s.near_median_spread
    assert spread["n"] >= 10
    assert spread["range_over_median"] > 0.25
    assert abs(s.spearman["theta0_arcsec"]) < 0.9
    assert abs(s.spearman["r0_m"]) < 0.7
    # the spread of the error over the database is moderate (IQR / median at 2')
    iqr = (s.quartiles_nm[2] - s.quartiles_nm[0]) / s.quartiles_nm[1]
    assert np.all(iqr < 0.45)


def test_r0_tells_about_the_error_beyond_theta0(default_db) -> None:
    # In Paranal's turbulence bad seeing brings a stronger free atmosphere, so at fixed θ0 a
    # smaller r0 (more turbulence, more of it low down, where the tomographic error per unit
    # Cn² dh is already near its high-altitude value but θ0's weight h^(5/3) is small) means
    # a larger error: in ln(error) = c + a ln θ0 + b ln r0, b is clearly negative. For one
    # profile shape scaled in strength a + b = -5/6; the data's mix of shapes lowers |a + b|.
    from tomoscope.atmosphere.calibration import log_error_fit

    par = default_db.parameters
    fit = log_error_fit(default_db.errors.column(2.0), par["theta0_arcsec"], par["r0_m"])
    assert fit["b_r0"] < -0.1
    assert fit["b_r0"] < -10 * fit["se_r0"]
    assert -5.0 / 6.0 < fit["a_theta0"] + fit["b_r0"] < 0.0


def test_averaged_profiles_are_pessimistic(default_db) -> None:
    # Farley et al. 2019: averaging profiles spreads their layers out, and spread-out turbulence
    # is reconstructed worse: the mean of the 50 profiles nearest the joint median of r0, θ0 and
    # error gives a larger error than the median of their own errors, at every asterism.
    from tomoscope.analysis.averaging import averaging_study

    par = default_db.parameters
    for k, ast in enumerate(default_db.asterisms_arcmin):
        study = averaging_study(default_db.profiles.heights_m, default_db.profiles.cn2dh,
                                default_db.errors.total_nm[:, k], float(ast), par["r0_m"],
                                par["theta0_arcsec"], system=default_db.system)
        assert study.stats["mean"]["error_nm"][-1] > 1.02 * study.member_median_error_nm[-1]
