"""TipTop/P3 ini and JSON readers, and round trips of every format tomoscope writes.

Round trips: write a profile set (or one profile, for the one-profile exports of the simulator
writer and the dashboard's downloads), read it back, the same profiles to 1e-12 relative.
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np
import pytest
from astropy.io import fits

from tomoscope.api import downloads
from tomoscope.atmosphere import export_sim
from tomoscope.atmosphere.formats import (
    FORMATS,
    ProfileFormatError,
    detect_format,
    json_document,
    read_profiles,
    write_profiles,
)
from tomoscope.atmosphere.generator import generate_paranal
from tomoscope.atmosphere.profileset import ProfileSet
from tomoscope.fourier import SystemConfig
from tomoscope.paths import data_dir

K500 = 2 * math.pi / 500e-9
ARCSEC = math.pi / 180 / 3600


def j_total(r0: float, wavelength: float = 500e-9) -> float:
    k = 2 * math.pi / wavelength
    return r0 ** (-5 / 3) / (0.423 * k**2)


@pytest.fixture(scope="module")
def sample() -> ProfileSet:
    return generate_paranal(n_nights=2, n_profiles=12, seed=11)


# The [atmosphere] section as TipTop's and P3's example parameter files write it
# (p3/aoSystem/parFiles/MavisMCAO.ini), with the [telescope] section that comes with it.
TIPTOP_EXAMPLE = """\
[telescope]
; telescope diameter in meters - required
TelescopeDiameter = 8.
; zenith angle in degrees - optional - default: 0.0
ZenithAngle = 30.0

[atmosphere]
; wavelength of definition of atmosphere statistics  -  optional - default 500e-9
Wavelength = 500e-9
; seeing at zenith in arcsec- required
Seeing = 0.6
; Outer scale in meter - optional - default: 25.0
L0 = 25.0
; Relative contribution of each layer (sum=1) - optional -  default: [1.0]
Cn2Weights = [0.59, 0.02, 0.04, 0.06, 0.01, 0.05, 0.09, 0.04, 0.05, 0.05]
; altitude of layers in meters - optional -  default [0.0]
Cn2Heights = [30, 140, 281, 562, 1125, 2250, 4500, 7750, 11000, 14000]
; wind speed values for each layer in m/s - optional -  default [10.0]
WindSpeed = [6.6, 5.9, 5.1, 4.5, 5.1, 8.3, 16.3, 10.2, 14.3, 17.5]
; wind direction for each layer in degrees - optional -  default [0.0]
WindDirection = [0., 0., 0., 0., 90., -90., -90., 90., 0., 0.]

[sources_science]
Wavelength = [1650e-9]
"""
WEIGHTS = [0.59, 0.02, 0.04, 0.06, 0.01, 0.05, 0.09, 0.04, 0.05, 0.05]
HEIGHTS = [30, 140, 281, 562, 1125, 2250, 4500, 7750, 11000, 14000]


def test_tiptop_example_reads_as_p3_reads_it(tmp_path: Path) -> None:
    path = tmp_path / "MavisMCAO.ini"
    path.write_text(TIPTOP_EXAMPLE)
    assert detect_format(path) == "tiptop-ini"
    ps, report = read_profiles(path)
    r0 = 0.976 * 500e-9 / (0.6 * ARCSEC)  # P3: r0 = 0.976 lambda / seeing
    np.testing.assert_array_equal(ps.heights_m, HEIGHTS)
    np.testing.assert_allclose(ps.cn2dh[0], np.array(WEIGHTS) / sum(WEIGHTS) * j_total(r0),
                               rtol=1e-12)
    assert ps.parameters()["r0_m"][0] == pytest.approx(r0, rel=1e-12)
    assert ps.ids.tolist() == ["MavisMCAO"]
    assert ps.wind_speed_m_s is not None and ps.wind_speed_m_s[0, 6] == 16.3
    text = report.summary()
    assert "L0 = 25.0: read, not kept" in text and "WindDirection" in text
    assert "[telescope]" in text  # other sections said to be not read


def test_ini_variants(tmp_path: Path) -> None:
    p = tmp_path / "a.ini"
    # r0_Value at another wavelength, unsorted heights, weights in percent
    p.write_text("[atmosphere]\nWavelength = 1.65e-6\nr0_Value = 0.6\n"
                 "Cn2Heights = [5000, 0]\nCn2Weights = [40, 60]\n")
    ps, report = read_profiles(p)
    np.testing.assert_array_equal(ps.heights_m, [0, 5000])
    total = j_total(0.6, 1.65e-6)
    np.testing.assert_allclose(ps.cn2dh[0], [0.6 * total, 0.4 * total], rtol=1e-12)
    assert any("sorted" in g for g in report.guessed)
    assert any("sum to 100" in g for g in report.guessed)
    # Seeing takes precedence over r0_Value, as in P3
    p.write_text("[atmosphere]\nSeeing = 1.0\nr0_Value = 0.3\nCn2Heights = [0]\n"
                 "Cn2Weights = [1]\n")
    ps, report = read_profiles(p)
    assert ps.parameters()["r0_m"][0] == pytest.approx(0.976 * 500e-9 / ARCSEC, rel=1e-12)
    assert any("precedence" in i for i in report.ignored)


@pytest.mark.parametrize(
    ("text", "keyword", "match"),
    [
        ("[telescope]\nTelescopeDiameter = 8\n", "[atmosphere]", "no \\[atmosphere\\]"),
        ("[atmosphere]\nSeeing = 0.6\nCn2Heights = [0, 1000]\nCn2Weights = [1]\n",
         "Cn2Weights", "1 weights for 2"),
        ("[atmosphere]\nSeeing = __import__('os')\n", "Seeing", "not evaluated"),
        ("[atmosphere]\nSeeing = 0.6\nCn2Heights = [0, 10]\nCn2Weights = [1.2, -0.2]\n",
         "Cn2Weights", "negative"),
        ("[atmosphere]\nSeeing = -1\n", "Seeing", "> 0"),
        ("[atmosphere]\nCn2Heights = [0]\n", "Seeing", "r0 unknown"),
        ("[atmosphere]\nSeeing = 0.6\nCn2Heights = [0, 0]\nCn2Weights = [0.5, 0.5]\n",
         "Cn2Heights", "given twice"),
        ("[atmosphere]\nSeeing = 0.6\nCn2Heights = [0, nan]\nCn2Weights = [0.5, 0.5]\n",
         "Cn2Heights", "list of numbers|not a number"),
        ("[atmosphere]\nSeeing = 0.6\nseeing = 0.7\n", "seeing", "given twice"),
        ("[atmosphere]\nSeeing = 0.6\nSeeing = 0.7\n", None, "not an ini file"),
        ("Seeing = 0.6\n", None, "not an ini file"),
    ],
)
def test_broken_ini(tmp_path: Path, text: str, keyword: str | None, match: str) -> None:
    p = tmp_path / "b.ini"
    p.write_text(text)
    with pytest.raises(ProfileFormatError, match=match) as info:
        read_profiles(p)
    assert info.value.file == str(p)
    if keyword is not None:
        assert info.value.keyword == keyword and f"keyword {keyword}" in str(info.value)


def test_ini_folder(tmp_path: Path) -> None:
    d = tmp_path / "ini"
    d.mkdir()
    (d / "good.ini").write_text(TIPTOP_EXAMPLE)
    (d / "bad_seeing.ini").write_text(TIPTOP_EXAMPLE.replace("Seeing = 0.6", "Seeing = 1.2"))
    assert detect_format(d) == "tiptop-ini"
    ps, report = read_profiles(d)
    assert ps.ids.tolist() == ["bad_seeing", "good"]
    r0 = ps.parameters()["r0_m"].to_numpy()
    assert r0[0] == pytest.approx(r0[1] / 2, rel=1e-12)  # twice the seeing: half the r0
    assert report.n_read == 2
    (d / "other.ini").write_text(TIPTOP_EXAMPLE.replace("14000]", "15000]"))
    with pytest.raises(ProfileFormatError, match="Cn2Heights differ") as info:
        read_profiles(d)
    assert info.value.file == str(d / "other.ini")


def test_eso35_json_reads(tmp_path: Path) -> None:
    from tomoscope.atmosphere.reference import ESO35_NAMES, reference_profile

    ps, report = read_profiles(data_dir() / "eso35.json")
    assert report.format == "json"
    assert ps.ids.tolist() == ["median", "Q1", "Q2", "Q3", "Q4"]
    for i, name in enumerate(ESO35_NAMES):
        np.testing.assert_allclose(ps.cn2dh[i], reference_profile(name).cn2dh, rtol=1e-12)


def test_broken_json(tmp_path: Path) -> None:
    p = tmp_path / "b.json"
    for text, match in (("{", "not valid JSON"), ("[1]", "JSON object"),
                        ('{"cn2dh": [1e-13]}', "no heights_m"),
                        ('{"heights_m": [0, 1], "cn2dh": [1e-13]}', "1 values for 2"),
                        ('{"heights_m": [0], "cn2dh": ["x"]}', "list of numbers"),
                        ("[" * 100000 + "]" * 100000, "nested too deeply|JSON object")):
        p.write_text(text)
        with pytest.raises(ProfileFormatError, match=match):
            read_profiles(p)


# --- round trips ------------------------------------------------------------------------------


def _close(a: ProfileSet, b: ProfileSet, wind: bool = True) -> None:
    np.testing.assert_allclose(b.heights_m, a.heights_m, rtol=1e-12)
    np.testing.assert_allclose(b.cn2dh, a.cn2dh, rtol=1e-12, atol=0)
    assert b.ids.tolist() == a.ids.tolist()
    if wind:
        assert a.wind_speed_m_s is not None and b.wind_speed_m_s is not None
        np.testing.assert_allclose(b.wind_speed_m_s, a.wind_speed_m_s, rtol=1e-12)


@pytest.mark.parametrize("fmt", FORMATS)
def test_every_written_format_reads_back(sample: ProfileSet, tmp_path: Path, fmt: str) -> None:
    folder_formats = ("scidar", "tiptop-ini")
    target = tmp_path / "out"
    if fmt in folder_formats:
        target.mkdir()
    else:
        target = tmp_path / {"csv-wide": "p.csv", "csv-long": "p.csv", "json": "p.json"}.get(
            fmt, "p.fits")
    written = write_profiles(sample, target, fmt)
    assert all(p.exists() for p in written)
    back, report = read_profiles(target)
    assert report.format == fmt and report.n_kept == len(sample)
    if fmt == "scidar":  # ids are night and row there
        np.testing.assert_allclose(back.cn2dh, sample.cn2dh, rtol=1e-12)
        return
    _close(sample, back, wind=fmt != "csv-wide")


def test_tomoscope_json_document_is_plain_json(sample: ProfileSet) -> None:
    doc = json.loads(json.dumps(json_document(sample)))
    assert doc["heights_m"] == sample.heights_m.tolist()
    assert doc["profiles"][3]["cn2dh"] == sample.cn2dh[3].tolist()


@pytest.mark.parametrize(("fmt", "name"), [("json", "s.json"), ("csv", "s.csv"),
                                            ("fits", "s.fits"), ("p3", "s.ini")])
def test_simulator_exports_read_back(sample: ProfileSet, tmp_path: Path, fmt: str,
                                     name: str) -> None:
    one = sample.subset(np.arange(1))
    assert one.wind_speed_m_s is not None
    path = tmp_path / name
    path.write_bytes(export_sim.render(fmt, heights_m=one.heights_m, cn2dh=one.cn2dh[0],
                                       wind_speed_m_s=one.wind_speed_m_s[0], name="s"))
    back, report = read_profiles(path)
    np.testing.assert_allclose(back.heights_m, one.heights_m, rtol=1e-12)
    np.testing.assert_allclose(back.cn2dh, one.cn2dh, rtol=1e-12, atol=0)
    np.testing.assert_allclose(back.wind_speed_m_s, one.wind_speed_m_s, rtol=1e-12)


def test_dashboard_downloads_read_back(sample: ProfileSet, tmp_path: Path) -> None:
    i = 4
    meta = {k: str(sample.meta[k].iat[i]) for k in ("id", "time", "night")}
    h, j = sample.heights_m, sample.cn2dh[i]
    wind = None if sample.wind_speed_m_s is None else sample.wind_speed_m_s[i]
    files = {
        "d.csv": downloads.profile_csv(meta, h, j),
        "d.fits": downloads.profile_fits(meta, h, j, []),
        "d.ini": downloads.profile_ini(meta, h, j, SystemConfig(), wind),  # L0 25 m
        "d.json": downloads.profile_json({**meta, "heights_m": h.tolist(), "cn2dh": j.tolist(),
                                          "wind_speed_m_s": None, "parameters": {},
                                          "errors": []}),
    }
    for name, data in files.items():
        path = tmp_path / name
        path.write_bytes(data)
        back, _ = read_profiles(path)
        np.testing.assert_allclose(back.heights_m, h, rtol=1e-12, err_msg=name)
        np.testing.assert_allclose(back.cn2dh[0], j, rtol=1e-12, atol=0, err_msg=name)
        if name != "d.ini":  # the ini names the file, not the profile
            assert back.ids.tolist() == [meta["id"]], name
    with fits.open(io.BytesIO(files["d.fits"])) as hdul:
        assert hdul["PROFILE"].header["PROF_ID"] == meta["id"]


# --- fuzz: any JSON or ini content gives a profile set or a ProfileFormatError ------------------

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_num = st.one_of(st.integers(-10**400, 10**400), st.floats(allow_nan=True, allow_infinity=True),
                 st.sampled_from([0, 1e-13, 2e-14, 0.15, 30.0, 1000.0]))
_json = st.recursive(st.one_of(st.none(), st.booleans(), _num, st.text(max_size=5)),
                     lambda kids: st.one_of(st.lists(kids, max_size=4),
                                            st.dictionaries(st.text(max_size=4), kids,
                                                            max_size=3)),
                     max_leaves=12)
_keys = st.sampled_from(["heights_m", "cn2dh", "profiles", "wind_speed_m_s", "r0_m",
                         "fractions_percent", "id", "time", "format", "version"])
_doc = st.dictionaries(_keys, st.one_of(_json, st.lists(_num, min_size=1, max_size=3),
                                        st.dictionaries(st.text(max_size=3),
                                                        st.dictionaries(_keys, _json,
                                                                        max_size=3),
                                                        max_size=2)), max_size=5)


def _read_any(tmp_path_factory: pytest.TempPathFactory, name: str, text: str) -> None:
    path = tmp_path_factory.mktemp("fz") / name
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    try:
        ps, report = read_profiles(path)
    except ProfileFormatError as exc:
        assert exc.file == str(path)
    else:
        assert report.n_kept == len(ps) > 0


@settings(max_examples=300, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(doc=_doc)
def test_fuzz_json(tmp_path_factory: pytest.TempPathFactory, doc: dict) -> None:
    _read_any(tmp_path_factory, "f.json", json.dumps(doc))


_value = st.one_of(_num.map(repr), st.lists(_num, max_size=4).map(repr),
                   st.text(max_size=8), st.sampled_from(["[0, 1000]", "[0.5, 0.5]", "0.6", "[]"]))


@settings(max_examples=300, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(items=st.dictionaries(st.sampled_from(["Seeing", "r0_Value", "Wavelength", "L0",
                                               "Cn2Heights", "Cn2Weights", "WindSpeed",
                                               "WindDirection", "seeing", "x"]),
                             _value, max_size=6),
       section=st.sampled_from(["atmosphere", "Atmosphere", "telescope"]))
def test_fuzz_ini(tmp_path_factory: pytest.TempPathFactory, items: dict, section: str) -> None:
    lines = [f"[{section}]"] + [f"{k} = {v}" for k, v in items.items()]
    _read_any(tmp_path_factory, "f.ini", "\n".join(lines) + "\n")
