"""``tomoscope tomo FILE`` on profile files: the system each file states, the file's own errors.

The downloads are written by the API's own writers (tests/api checks them over HTTP) for a
system that is not the reference one, with the engine's errors at two asterisms in them: reading
such a file back must give those numbers. The TipTop ini is a small hand-written one
(tests/atmosphere/data/ltao_4lgs.ini), whose system the test states from its text.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from tomoscope.api import downloads
from tomoscope.atmosphere import profile as prof
from tomoscope.cli.main import main
from tomoscope.fourier import SystemConfig, tomographic_error

DATA = Path(__file__).parents[1] / "atmosphere" / "data"
INI = DATA / "ltao_4lgs.ini"
ESO_FITS = Path(__file__).parents[1] / "data" / "cn2_eso_258292_2.fits"
H = np.array([0.0, 1500.0, 6000.0, 14000.0])
J = np.array([3e-13, 8e-14, 6e-14, 3e-14])
SYSTEM = SystemConfig(telescope_diameter_m=20.0, subaperture_m=0.4, dm_pitch_m=0.4, n_lgs=4,
                      lgs_altitude_m=None, outer_scale_m=40.0, noise_rad2=0.3,
                      wavelength_m=1.65e-6, zenith_deg=25.0)
ASTERISMS = [1.0, 3.0]


def tomo(capsys, *args: str) -> tuple[int, object, str]:
    code = main(["tomo", *args])
    out, err = capsys.readouterr()
    return code, (json.loads(out) if code == 0 else out), err


@pytest.fixture(scope="module")
def downloads_of_one_profile(tmp_path_factory) -> tuple[dict[str, Path], list[dict]]:
    """The JSON, FITS and CSV download of one profile, errors at SYSTEM for Θ = 1′, 3′."""
    res = tomographic_error(H, J, SYSTEM, ASTERISMS)
    errors = [{"asterism_arcmin": a, "total_nm": float(res.total_nm[k]),
               "tomography_nm": float(res.tomography_nm[k]),
               "noise_nm": float(res.noise_nm[k]), "percentile": None}
              for k, a in enumerate(ASTERISMS)]
    meta = {"id": "P-7", "time": "2019-05-04T03:02:01", "night": "2019-05-03"}
    detail = {**meta, "heights_m": H.tolist(), "cn2dh": J.tolist(), "wind_speed_m_s": None,
              "parameters": {}, "errors": errors, "system": SYSTEM.to_dict()}
    folder = tmp_path_factory.mktemp("downloads")
    files = {"json": folder / "P-7.json", "fits": folder / "P-7.fits",
             "csv": folder / "P-7.csv"}
    files["json"].write_bytes(downloads.profile_json(detail))
    files["fits"].write_bytes(downloads.profile_fits(meta, H, J, errors, SYSTEM))
    files["csv"].write_bytes(downloads.profile_csv(meta, H, J))
    return files, errors


@pytest.mark.parametrize("kind", ["json", "fits"])
def test_a_download_is_answered_with_its_system_and_its_own_errors(
        downloads_of_one_profile, kind, capsys):
    files, errors = downloads_of_one_profile
    code, ans, err = tomo(capsys, str(files[kind]))
    assert code == 0, err
    assert [a["id"] for a in ans] == ["P-7", "P-7"]
    assert [a["asterism_diameter_arcmin"] for a in ans] == ASTERISMS
    for a, e in zip(ans, errors, strict=True):
        for name in ("total_nm", "tomography_nm", "noise_nm"):
            assert math.isclose(a[name], e[name], rel_tol=1e-12), (kind, name)
        assert a["tomo_nm"] == a["total_nm"]
        assert a["system"]["zenith_deg"] == 25.0 and a["system"]["lgs_altitude_m"] is None
    assert "zenith_deg = 25" in err


def test_a_csv_states_no_system_so_options_give_it(downloads_of_one_profile, capsys):
    files, errors = downloads_of_one_profile
    code, ans, err = tomo(capsys, str(files["csv"]))
    assert code == 0, err
    assert "reference system" in err
    ref = tomographic_error(H, J, SystemConfig())
    assert math.isclose(ans[0]["total_nm"], float(ref.total_nm[0]), rel_tol=1e-12)
    overrides = {k: v for k, v in SYSTEM.to_dict().items() if k != "asterism_diameter_arcmin"}
    code, ans, err = tomo(capsys, str(files["csv"]), "--system", json.dumps(overrides),
                          "--asterisms", "1", "3", "--quiet")
    assert code == 0 and err == ""
    assert [round(a["noise_nm"], 9) for a in ans] == [round(e["noise_nm"], 9) for e in errors]
    assert [round(a["total_nm"], 9) for a in ans] == [round(e["total_nm"], 9) for e in errors]


def test_a_tiptop_ini_is_answered_for_the_system_it_states(capsys):
    code, ans, err = tomo(capsys, str(INI))
    assert code == 0, err
    # the file, read by hand: P3's r0 = 0.976 λ / seeing, weights of the total J;
    # NoiseVariance is in rad² at the science wavelength (P3's convention)
    r0 = 0.976 * 500e-9 / (0.7 * prof.ARCSEC)
    j = np.array([0.6, 0.25, 0.15]) * float(prof.cn2dh_total_from_r0(r0, 500e-9))
    stated = SystemConfig(telescope_diameter_m=8.0, zenith_deg=30.0, outer_scale_m=30.0,
                          wavelength_m=2.2e-6, n_lgs=4, asterism_diameter_arcmin=1.5,
                          lgs_altitude_m=88_000.0, subaperture_m=0.4, dm_pitch_m=0.4,
                          noise_rad2=0.2, noise_wavelength_m=2.2e-6)
    ref = tomographic_error(np.array([0.0, 4000.0, 12000.0]), j, stated)
    (a,) = ans
    assert a["id"] == "ltao_4lgs"
    for name, want in (("tomography_nm", ref.tomography_nm[0]), ("noise_nm", ref.noise_nm[0]),
                       ("total_nm", ref.total_nm[0])):
        assert math.isclose(a[name], float(want), rel_tol=1e-9), name
    assert a["system"]["n_lgs"] == 4 and a["system"]["zenith_deg"] == 30.0
    # the report says where each value came from and what the model leaves out
    assert "zenith_deg = 30 from [telescope] ZenithAngle" in err
    assert "ObscurationRatio" in err and "[RTC]" in err
    # and several asterisms on request: the file's Θ replaced, the error grows with it
    code, ans, _ = tomo(capsys, str(INI), "--asterisms", "0.5", "1.5", "3")
    assert code == 0
    assert math.isclose(ans[1]["total_nm"], a["total_nm"], rel_tol=1e-12)
    assert ans[0]["tomography_nm"] < ans[1]["tomography_nm"] < ans[2]["tomography_nm"]


def test_a_value_out_of_range_names_the_ini_key(tmp_path, capsys):
    bad = tmp_path / "steep.ini"
    bad.write_text(INI.read_text().replace("ZenithAngle = 30.0", "ZenithAngle = 80.0"))
    code, out, err = tomo(capsys, str(bad))
    assert code == 2 and out == ""
    assert "[telescope] ZenithAngle" in err and "zenith_deg" in err and "Traceback" not in err


def test_the_tools_own_json_of_many_profiles(tmp_path, capsys):
    # ESO's profile image, through `tomoscope import --out x.json`, then tomo on that JSON
    out = tmp_path / "eso.json"
    assert main(["import", str(ESO_FITS), "--out", str(out)]) == 0
    capsys.readouterr()
    code, ans, err = tomo(capsys, str(out), "--asterisms", "1", "2")
    assert code == 0, err
    doc = json.loads(out.read_text())
    h = np.array(doc["heights_m"])
    j = np.array([p["cn2dh"] for p in doc["profiles"]])
    ref = tomographic_error(h, j, SystemConfig(), [1.0, 2.0]).total_nm
    assert [a["id"] for a in ans] == [i for p in doc["profiles"] for i in [p["id"]] * 2]
    np.testing.assert_allclose([a["total_nm"] for a in ans], ref.ravel(), rtol=1e-12)


def test_an_ini_stating_photons_gets_p3s_own_noise(tmp_path, capsys):
    # TipTop files state the noise as photons; where P3's noise does not depend on the seeing
    # (a centre of gravity, no read-out noise, pixels wider than the spot) it is taken as P3
    # computes it: P3 itself is the reference
    aosystem = pytest.importorskip("p3.aoSystem.aoSystem")
    capsys.readouterr()  # what P3 prints as it is imported
    text = INI.read_text().replace(
        "NoiseVariance = [0.2, 0.2, 0.2, 0.2]",
        "NumberPhotons = [40, 40, 40, 40]\nSigmaRON = 0.0\nExcessNoiseFactor = 2.0\n"
        "Algorithm = 'cog'\nPixelScale = 5000\nFieldOfView = 8\nNoiseVariance = [None]")
    text = text.replace("[sources_science]",
                        "[sensor_science]\nPixelScale = 20\nFieldOfView = 128\n\n[sources_science]")
    f = tmp_path / "photons.ini"
    f.write_text(text)
    code, ans, err = tomo(capsys, str(f))
    assert code == 0, err
    p3 = aosystem.aoSystem(str(f))
    want = float(np.mean(p3.wfs.NoiseVariance(0.1, 589e-9)))  # rad² at 589 nm
    capsys.readouterr()  # what P3 printed
    assert math.isclose(ans[0]["system"]["noise_rad2"], want, rel_tol=1e-12)
    assert ans[0]["system"]["noise_wavelength_m"] == 589e-9
    assert "NumberPhotons" in err
    # with read-out noise P3's noise depends on the detector and the seeing: not taken, said
    f.write_text(text.replace("SigmaRON = 0.0", "SigmaRON = 3.0"))
    code, ans, err = tomo(capsys, str(f))
    assert code == 0 and ans[0]["system"]["noise_rad2"] == 1.0
    assert "reference noise" in err
