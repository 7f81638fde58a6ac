"""The TipTop parameter file of every profile (reference profiles included) and the TipTop
companion's routes: the job flow, and the answer without the extra."""

from __future__ import annotations

import ast
import configparser
import time

import numpy as np
import pytest

from tomoscope.atmosphere.formats.tiptop_ini import read_tiptop_ini
from tomoscope.atmosphere.reference import reference_profile
from tomoscope.service import tiptop
from tomoscope.service.results import TipTopBudgetOut

API = "/api/v1"


def _ini(client, pid: str, **params: str) -> configparser.ConfigParser:  # type: ignore[no-untyped-def]
    r = client.get(f"{API}/databases/default/profiles/{pid}/download",
                   params={"format": "ini", **params})
    assert r.status_code == 200, r.text
    cp = configparser.ConfigParser(inline_comment_prefixes=(";",))
    cp.optionxform = str  # type: ignore[assignment,method-assign]
    cp.read_string(r.text)
    return cp


@pytest.mark.parametrize("name", ["eso35-median", "eso35-q4"])
def test_reference_profiles_export_as_tiptop_files(session_client, tmp_path, name) -> None:  # type: ignore[no-untyped-def]
    """The ESO profiles (comparison profiles of the database) download as ini; the file reads
    back to the published profile with its winds, at the band asked."""
    cp = _ini(session_client, name, band="K")
    path = tmp_path / f"{name}.ini"
    with path.open("w") as fh:
        cp.write(fh)
    back = read_tiptop_ini(path)
    ref = reference_profile(name)
    np.testing.assert_allclose(back.heights_m, ref.heights_m)
    np.testing.assert_allclose(back.cn2dh[0], ref.cn2dh, rtol=1e-9)
    assert back.wind_speed_m_s is not None
    np.testing.assert_allclose(back.wind_speed_m_s[0], ref.wind_speed_m_s)
    assert ast.literal_eval(cp["sources_science"]["Wavelength"]) == [2.2e-6]
    # the noise is given as photons (P3 scales it to the science wavelength itself)
    assert "NoiseVariance" not in cp["sensor_HO"]


def test_unknown_profile_is_404(session_client) -> None:  # type: ignore[no-untyped-def]
    r = session_client.get(f"{API}/databases/default/profiles/nope/download",
                           params={"format": "ini"})
    assert r.status_code == 404 and "nope" in r.json()["detail"]


def test_without_the_extra_the_answer_names_it(session_client, api_db, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setattr(tiptop, "available", lambda: False)
    status = session_client.get(f"{API}/tiptop").json()
    assert status["available"] is False and "tomoscope[tiptop]" in status["message"]
    pid = api_db.profiles.ids[0]
    r = session_client.post(f"{API}/databases/default/profiles/{pid}/tiptop")
    assert r.status_code == 404
    assert "tiptop' extra" in r.json()["detail"]


def test_job_runs_the_budget_with_progress(session_client, api_db, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """The job machinery around TipTop (TipTop itself runs in tests/service/test_tiptop_run.py):
    the profile, asterism and band reach the run, progress is reported, the result is kept and
    the same request answers the same job."""
    seen: dict[str, object] = {}

    def fake(heights, cn2dh, system, **kw):  # type: ignore[no-untyped-def]
        seen.update(kw, cn2dh=cn2dh)
        kw["progress"](0.5)
        return TipTopBudgetOut(
            science_wavelength_m=kw["science_wavelength_m"], fitting_nm=1, aliasing_nm=2,
            spatio_temporal_nm=3, servo_lag_nm=1, tomography_nm=2.8, noise_nm=4, total_nm=6,
            strehl_marechal=0.9, strehl_psf=None, fwhm_mas=None, ee_fraction=None,
            ee_radius_mas=tiptop.EE_RADIUS_MAS)

    monkeypatch.setattr(tiptop, "available", lambda: True)
    monkeypatch.setattr(tiptop, "profile_budget", fake)
    pid = api_db.profiles.ids[3]
    url = f"{API}/databases/default/profiles/{pid}/tiptop"
    r = session_client.post(url, params={"asterism": 4, "band": "H"})
    assert r.status_code in (200, 202), r.text  # 200 if already done by the time it answers
    jid = r.json()["id"]
    for _ in range(200):
        job = session_client.get(f"{API}/tiptop/jobs/{jid}").json()
        if job["status"] in ("done", "failed"):
            break
        time.sleep(0.05)
    assert job["status"] == "done", job
    assert job["result"]["science_wavelength_m"] == 1.65e-6 and job["progress"] == 1.0
    assert seen["asterism_arcmin"] == 4.0
    np.testing.assert_array_equal(seen["cn2dh"], api_db.profiles.cn2dh[3])
    again = session_client.post(url, params={"asterism": 4, "band": "H"})
    assert again.status_code == 200 and again.json()["id"] == jid
    assert session_client.get(f"{API}/tiptop/jobs/0123").status_code == 404
