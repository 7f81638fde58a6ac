"""The profile-insight endpoints (explain, paper scaling fit) and the complete TipTop file and the
FITS header of a profile download."""

from __future__ import annotations

import configparser
import io

import numpy as np
import pytest

API = "/api/v1"


def test_explain_profile_splits_the_error_by_altitude(session_client, api_db):
    i = 3
    pid = api_db.profiles.ids[i]
    r = session_client.get(f"{API}/databases/default/profiles/{pid}/explain")
    assert r.status_code == 200, r.text
    d = r.json()
    assert d["id"] == pid
    ast = api_db.errors.asterisms_arcmin
    np.testing.assert_allclose(d["asterisms_arcmin"], ast)
    # the full profile's error is the table's (same engine and system, its accuracy target)
    np.testing.assert_allclose(d["full_nm"], api_db.errors.total_nm[i], rtol=1e-2)
    shares = [g["cn2_share"] for g in d["groups"]]
    assert sum(shares) == pytest.approx(1.0)
    h, j = api_db.profiles.heights_m, api_db.profiles.cn2dh[i]
    for g in d["groups"]:
        hi = np.inf if g["hi_m"] is None else g["hi_m"]
        m = (h >= g["lo_m"]) & (h < hi)
        assert g["cn2_share"] == pytest.approx(j[m].sum() / j.sum())
        full = np.asarray(d["full_nm"])
        np.testing.assert_allclose(g["cost_nm2"], full**2 - np.asarray(g["without_nm"]) ** 2,
                                   rtol=1e-9)
        # removing turbulence never adds error (see tests/analysis/test_contribution.py)
        assert all(c > -1e-2 * f**2 for c, f in zip(g["cost_nm2"], full, strict=True))


def test_explain_unknown_profile_is_404(session_client):
    r = session_client.get(f"{API}/databases/default/profiles/no-such-id/explain")
    assert r.status_code == 404 and "no-such-id" in r.json()["detail"]


def test_scaling_fit_takes_sigma0_at_zero(session_client, api_db):
    pid = api_db.profiles.ids[0]
    r = session_client.get(f"{API}/databases/default/scaling-fit",
                           params={"ids": f"{pid},eso35-median"})
    assert r.status_code == 200, r.text
    d = r.json()
    assert d["asterisms_arcmin"][0] == 0.0 and d["fit_range_arcmin"] == [0.0, 4.0]
    assert [it["id"] for it in d["items"]] == [pid, "eso35-median"]
    for it in d["items"]:
        assert it["sigma0_nm2"] == pytest.approx(it["total_nm"][0] ** 2, rel=1e-12)
        assert it["model_nm"][0] == pytest.approx(it["total_nm"][0], rel=1e-12)
        assert isinstance(it["fails"], bool) and it["misfit"] >= 0
    bad = session_client.get(f"{API}/databases/default/scaling-fit",
                             params={"ids": pid, "lo": 3, "hi": 2})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["query", "hi"]


def _ini(session_client, pid: str) -> str:
    r = session_client.get(f"{API}/databases/default/profiles/{pid}/download",
                           params={"format": "ini"})
    assert r.status_code == 200
    return r.text


def test_tiptop_file_describes_the_system(session_client, api_db):
    pid = api_db.profiles.ids[1]
    cp = configparser.ConfigParser()
    cp.optionxform = str  # TipTop's keys are case-sensitive
    cp.read_string(_ini(session_client, pid))
    sys = api_db.system
    # every section TipTop's HO-only files have (tiptop/perfTest/*.ini)
    assert set(cp.sections()) >= {"telescope", "atmosphere", "sources_science", "sources_HO",
                                  "sensor_science", "sensor_HO", "DM", "RTC"}
    assert float(cp["telescope"]["TelescopeDiameter"]) == sys.telescope_diameter_m
    ho = cp["sources_HO"]
    zen = np.array(eval(ho["Zenith"]))  # Python list literals, as TipTop reads them
    az = np.array(eval(ho["Azimuth"]))
    assert zen.size == az.size == sys.n_lgs
    theta = 2.0 if 2.0 in api_db.errors.asterisms_arcmin else api_db.errors.asterisms_arcmin[0]
    np.testing.assert_allclose(zen, theta / 2 * 60)  # radius in arcsec
    np.testing.assert_allclose(np.diff(az), 360 / sys.n_lgs)
    assert float(ho["Height"]) == sys.lgs_altitude_m
    assert float(eval(cp["DM"]["DmPitchs"])[0]) == sys.dm_pitch_m
    n_layers = int(np.count_nonzero(api_db.profiles.cn2dh[1]))
    assert int(cp["DM"]["NumberReconstructedLayers"]) == n_layers


def test_p3_loads_the_tiptop_file(session_client, api_db, tmp_path, monkeypatch):
    """TipTop's HO model is P3's: its aoSystem reads the whole file without complaint."""
    monkeypatch.setenv("P3_DISABLE_GPU", "TRUE")
    p3 = pytest.importorskip("p3.aoSystem.aoSystem")
    from tomoscope.atmosphere import profile as prof

    pid = api_db.profiles.ids[2]
    path = tmp_path / "t.ini"
    path.write_text(_ini(session_client, pid))
    s = p3.aoSystem(str(path))
    j = api_db.profiles.cn2dh[2]
    sys = api_db.system
    assert s.tel.D == pytest.approx(sys.telescope_diameter_m)
    assert s.atm.r0 == pytest.approx(float(prof.r0_from_cn2dh(j)), rel=1e-9)
    assert s.lgs.nSrc == sys.n_lgs and s.lgs.height[0] == pytest.approx(sys.lgs_altitude_m)
    assert s.dms.pitch[0] == pytest.approx(sys.dm_pitch_m)
    # P3's own WFS noise model gives the system's noise at the WFS wavelength, and scales it to
    # any science wavelength the user writes (the file holds no NoiseVariance, which P3 would
    # take at the science wavelength whatever it is)
    lam = sys.noise_wavelength_m
    r0_wfs = s.atm.r0 * (lam / 500e-9) ** 1.2
    np.testing.assert_allclose(s.wfs.NoiseVariance(r0_wfs, lam), sys.noise_rad2, rtol=1e-9)
    at_k = s.wfs.computeNoiseVarianceAtWavelength(2.2e-6, lam, s.atm.r0)
    np.testing.assert_allclose(at_k, sys.noise_rad2 * (lam / 2.2e-6) ** 2, rtol=1e-9)


def test_fits_header_carries_the_system(session_client, api_db):
    from astropy.io import fits

    pid = api_db.profiles.ids[0]
    r = session_client.get(f"{API}/databases/default/profiles/{pid}/download",
                           params={"format": "fits"})
    with fits.open(io.BytesIO(r.content)) as hdul:
        h = hdul["PROFILE"].header
    sys = api_db.system
    assert h["TELDIAM"] == sys.telescope_diameter_m and h["NGUIDE"] == sys.n_lgs
    assert h["GSTYPE"] == "LGS" and h["LGSALT"] == sys.lgs_altitude_m
    assert h["WFSNOISE"] == sys.noise_rad2 and h["NOISEWL"] == sys.noise_wavelength_m
    assert h["L0"] == sys.outer_scale_m and h["DMPITCH"] == sys.dm_pitch_m
    # counted from 1 (docs/api.md), named as the JSON answers' total, tomography, noise
    assert "AST0" not in h
    for k, a in enumerate(api_db.errors.asterisms_arcmin, start=1):
        assert h[f"AST{k}"] == a
        assert h[f"TOTAL{k}"] == pytest.approx(api_db.errors.total_nm[0, k - 1])
        assert h[f"TOMOG{k}"] == pytest.approx(api_db.errors.tomography_nm[0, k - 1])
        assert h[f"NOISE{k}"] == pytest.approx(api_db.errors.noise_nm[0, k - 1])
