import numpy as np
import pytest

from tomoscope.atmosphere import profile as prof
from tomoscope.atmosphere.compression import equivalent_layers

H = np.arange(100) * 250.0


def _profiles(n=50, seed=0):
    rng = np.random.default_rng(seed)
    j = rng.lognormal(-33, 1.5, (n, H.size))
    j[:, rng.random(H.size) < 0.3] = 0.0  # zero bins occur in measured profiles
    j[:, 0] += 1e-13
    return j


@pytest.mark.parametrize("method", ["equal-height", "equal-turbulence"])
@pytest.mark.parametrize("n", [1, 2, 3, 7, 10, 35, 99, 100, 150])
def test_r0_theta0_preserved_and_nothing_dropped(method, n):
    j = _profiles()
    c = equivalent_layers(H, j, n, method)
    assert c.cn2dh.shape == (50, n)
    hh = np.nan_to_num(c.heights_m)  # empty slabs carry no turbulence
    np.testing.assert_allclose(prof.r0_from_cn2dh(c.cn2dh), prof.r0_from_cn2dh(j), rtol=1e-12)
    moment_in = (j * H ** (5 / 3)).sum(axis=1)
    moment_out = (c.cn2dh * hh ** (5 / 3)).sum(axis=1)
    np.testing.assert_allclose(moment_out, moment_in, rtol=1e-12)
    theta_in = prof.theta0_rad(j, H)
    theta_out = np.array([prof.theta0_rad(*c.layers(i)[::-1]) for i in range(j.shape[0])])
    np.testing.assert_allclose(theta_out, theta_in, rtol=1e-12)
    # every input layer's turbulence is in exactly one output layer: totals per slab add up,
    # and each non-zero input layer is inside a non-empty slab
    assert np.all(c.cn2dh >= 0)
    assert np.all(c.n_nonempty >= 1)
    if method == "equal-height":
        # the slab containing each input layer holds at least that layer's turbulence
        slab = np.clip(np.searchsorted(c.edges_m[1:-1], H, side="right"), 0, n - 1)
        assert np.all(c.cn2dh[:, slab] >= j * (1 - 1e-12))
    for i in range(3):
        hs, js = c.layers(i)
        assert np.all(np.diff(hs) > 0)
        assert js.sum() == pytest.approx(j[i].sum(), rel=1e-12)


def test_equal_height_slabs_by_hand():
    h = np.array([0.0, 1000.0, 2000.0, 3000.0])
    j = np.array([1.0, 2.0, 3.0, 4.0]) * 1e-14
    c = equivalent_layers(h, j, 2)  # edges 0, 1500, 3000
    np.testing.assert_allclose(c.edges_m, [0, 1500, 3000])
    np.testing.assert_allclose(c.cn2dh, [3e-14, 7e-14])
    np.testing.assert_allclose(
        c.heights_m,
        [(2 * 1000 ** (5 / 3) / 3) ** 0.6,
         ((3 * 2000 ** (5 / 3) + 4 * 3000 ** (5 / 3)) / 7) ** 0.6],
    )


def test_empty_slab_and_single_layer():
    h = np.array([0.0, 100.0, 10_000.0])
    j = np.array([[1e-13, 1e-14, 5e-14]])
    c = equivalent_layers(h, j, 4)  # slabs of 2.5 km: the two middle ones are empty
    assert c.n_nonempty.tolist() == [2]
    assert c.cn2dh[0, 1] == 0 and c.cn2dh[0, 2] == 0
    assert np.isnan(c.heights_m[0, 1])
    assert c.heights_m[0, 3] == pytest.approx(10_000.0, rel=1e-14)
    one = equivalent_layers(h, j, 1)
    assert one.cn2dh[0, 0] == pytest.approx(j.sum(), rel=1e-15)
    assert one.heights_m[0, 0] == pytest.approx(float(prof.mean_height_m(j, h)[0]), rel=1e-12)


def test_equal_turbulence_balances_strength():
    j = np.full(H.size, 1e-15)
    c = equivalent_layers(H, j, 4, "equal-turbulence")
    np.testing.assert_allclose(c.cn2dh, 25e-15, rtol=1e-12)
    strong_ground = j.copy()
    strong_ground[0] = 1e-12
    c2 = equivalent_layers(H, strong_ground, 4, "equal-turbulence")
    assert c2.cn2dh[0] == pytest.approx(1e-12)  # the ground layer is not split
    assert c2.n_nonempty == 2


def test_explicit_edges_and_leading_shape():
    j = _profiles(6).reshape(2, 3, H.size)
    c = equivalent_layers(H, j, 0, edges_m=[0, 500, 5000, 30_000])
    assert c.cn2dh.shape == (2, 3, 3) and c.method == "edges"
    np.testing.assert_allclose(c.cn2dh[..., 0], j[..., :2].sum(-1), rtol=1e-13)


def test_bad_input():
    with pytest.raises(ValueError, match="n_layers"):
        equivalent_layers(H, _profiles(2), 0)
    with pytest.raises(ValueError, match="method"):
        equivalent_layers(H, _profiles(2), 3, "quantiles")
    with pytest.raises(ValueError, match="edges_m"):
        equivalent_layers(H, _profiles(2), 3, edges_m=[100, 20_000])
    with pytest.raises(ValueError, match="cn2dh"):
        equivalent_layers(H, -_profiles(2), 3)


# -- export of compressed profiles for Monte-Carlo simulators ---------------------------------

def _compressed_one():
    j = _profiles(1)[0]
    c = equivalent_layers(H, j, 10)
    h, jj = c.layers(0)
    return {"heights_m": h, "cn2dh": jj, "wind_speed_m_s": np.linspace(5, 30, h.size),
            "name": "test-10"}


def test_json_csv_fits_round_trip(tmp_path):
    import csv
    import json

    from astropy.io import fits

    from tomoscope.atmosphere import export_sim

    prof_in = _compressed_one()
    r0 = float(prof.r0_from_cn2dh(prof_in["cn2dh"]))
    d = json.loads(export_sim.write_profile(tmp_path / "p.json", **prof_in).read_text())
    np.testing.assert_array_equal(d["cn2dh"], prof_in["cn2dh"])
    assert d["r0_m"] == pytest.approx(r0, rel=1e-14) and d["wind_direction_deg"] is None
    assert sum(d["fractions"]) == pytest.approx(1.0)
    with open(export_sim.write_profile(tmp_path / "p.csv", **prof_in), newline="") as fh:
        rows = list(csv.DictReader(fh))
    np.testing.assert_array_equal([float(r["height_m"]) for r in rows], prof_in["heights_m"])
    np.testing.assert_array_equal([float(r["cn2dh_m13"]) for r in rows], prof_in["cn2dh"])
    assert rows[0]["wind_direction_deg"] == ""
    with fits.open(export_sim.write_profile(tmp_path / "p.fits", **prof_in)) as hdul:
        t = hdul["PROFILE"]
        np.testing.assert_array_equal(t.data["CN2DH"], prof_in["cn2dh"])
        np.testing.assert_array_equal(t.data["WINDSPD"], prof_in["wind_speed_m_s"])
        assert t.header["R0"] == pytest.approx(r0, rel=1e-14)
        assert t.header["NLAYERS"] == prof_in["heights_m"].size
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.csv", "p.fits", "p.json"]


def test_p3_ini_section_keys_and_r0():
    import ast
    import configparser

    from tomoscope.atmosphere import export_sim

    prof_in = _compressed_one()
    cfg = configparser.ConfigParser()
    cfg.read_string(export_sim.format_p3_ini(**prof_in))
    atm = cfg["atmosphere"]
    assert set(atm) == {"wavelength", "seeing", "l0", "cn2weights", "cn2heights", "windspeed",
                        "winddirection"}
    w = np.asarray(ast.literal_eval(atm["Cn2Weights"]))
    assert abs(w.sum() - 1) < 1e-12
    np.testing.assert_array_equal(ast.literal_eval(atm["Cn2Heights"]), prof_in["heights_m"])
    lam = float(atm["Wavelength"])
    r0_p3 = 0.976 * lam / float(atm["Seeing"]) * 3600 * 180 / np.pi  # P3's conversion
    assert r0_p3 == pytest.approx(float(prof.r0_from_cn2dh(prof_in["cn2dh"])), rel=1e-12)


@pytest.mark.p3
def test_p3_reads_the_section(tmp_path, monkeypatch):
    import configparser
    import os

    monkeypatch.setenv("P3_DISABLE_GPU", "TRUE")
    import p3.aoSystem as p3pkg
    import p3.aoSystem.aoSystem as p3  # tests marked p3 need astro-p3 (tests/conftest.py)

    from tomoscope.atmosphere import export_sim

    prof_in = _compressed_one()
    base = configparser.ConfigParser()
    base.optionxform = str  # P3's keys are case-sensitive
    base.read(os.path.join(os.path.dirname(p3pkg.__file__), "parFiles", "HarmoniLTAO.ini"))
    ours = configparser.ConfigParser()
    ours.optionxform = str
    ours.read_string(export_sim.format_p3_ini(**prof_in))
    base["atmosphere"] = dict(ours["atmosphere"])
    base["telescope"]["ZenithAngle"] = "0.0"
    path = tmp_path / "sys.ini"
    with open(path, "w") as fh:
        base.write(fh)
    sysm = p3.aoSystem(str(path))
    assert sysm.atm.r0 == pytest.approx(float(prof.r0_from_cn2dh(prof_in["cn2dh"])), rel=1e-9)
    np.testing.assert_allclose(sysm.atm.heights, prof_in["heights_m"], rtol=1e-12)
    np.testing.assert_allclose(sysm.atm.weights, prof_in["cn2dh"] / prof_in["cn2dh"].sum(),
                               rtol=1e-12)


def test_export_bad_input(tmp_path):
    from tomoscope.atmosphere import export_sim

    with pytest.raises(ValueError, match="fmt: cannot tell"):
        export_sim.write_profile(tmp_path / "p.txt", heights_m=[0.0], cn2dh=[1e-13])
    with pytest.raises(ValueError, match="wind_speed_m_s"):
        export_sim.format_json(heights_m=[0.0, 1.0], cn2dh=[1e-13, 1e-14], wind_speed_m_s=[1.0])
