"""FITS profile images (the ESO-258292 layout and its relatives) and hostile FITS files.

The images are built here from the published layout: ``data/eso35.json`` holds the numbers of
ESO-258292 (read from the same file as ``tests/data/cn2_eso_258292_2.fits``), so what the reader
returns is compared with the closed form J = fraction / sum * (0.423 k^2)^-1 r0^(-5/3).
"""

from __future__ import annotations

import gzip
import json
import math
import zlib
from pathlib import Path

import numpy as np
import pytest
from astropy.io import fits

from tomoscope.atmosphere.formats import (
    ImageOptions,
    ProfileFormatError,
    detect_format,
    read_profiles,
)
from tomoscope.atmosphere.formats.fits_safety import MAX_FITS_BYTES
from tomoscope.atmosphere.reference import ESO35_NAMES, reference_profile
from tomoscope.paths import data_dir

DATA = Path(__file__).resolve().parents[1] / "data"
K500 = 2 * math.pi / 500e-9


def j_closed_form(fractions: np.ndarray, r0: float) -> np.ndarray:
    w = np.asarray(fractions, float)
    return w / w.sum() * r0 ** (-5 / 3) / (0.423 * K500**2)


@pytest.fixture(scope="module")
def eso() -> dict:
    with open(data_dir() / "eso35.json", encoding="utf-8") as fh:
        return json.load(fh)


KEYS = ("median", "Q1", "Q2", "Q3", "Q4")


def eso_image(eso: dict) -> fits.PrimaryHDU:
    """The ESO-258292 11 x 35 layout: altitudes (m), 5 percent rows, 5 wind rows, R0 keys."""
    rows = [eso["heights_m"]]
    rows += [eso["profiles"][k]["fractions_percent"] for k in KEYS]
    rows += [eso["profiles"][k]["wind_speed_m_s"] for k in KEYS]
    hdu = fits.PrimaryHDU(np.array(rows, dtype=float))
    for k in KEYS:
        hdu.header[f"R0{k.upper()}"] = eso["profiles"][k]["r0_m"]
    return hdu


def write(hdu: fits.PrimaryHDU | fits.HDUList, path: Path) -> Path:
    (hdu if isinstance(hdu, fits.HDUList) else fits.HDUList([hdu])).writeto(path)
    return path


def test_eso_layout_reads_to_the_published_profiles(eso: dict, tmp_path: Path) -> None:
    path = write(eso_image(eso), tmp_path / "eso.fits")
    assert detect_format(path) == "fits-image"
    ps, report = read_profiles(path)
    assert ps.ids.tolist() == ["MEDIAN", "Q1", "Q2", "Q3", "Q4"]
    np.testing.assert_array_equal(ps.heights_m, eso["heights_m"])
    for i, k in enumerate(KEYS):
        p = eso["profiles"][k]
        np.testing.assert_allclose(ps.cn2dh[i], j_closed_form(p["fractions_percent"], p["r0_m"]),
                                   rtol=1e-12)
        assert ps.parameters()["r0_m"][i] == pytest.approx(p["r0_m"], rel=1e-12)
        assert ps.wind_speed_m_s is not None
        np.testing.assert_array_equal(ps.wind_speed_m_s[i], p["wind_speed_m_s"])
    text = report.summary()
    assert "wind speeds (m/s): rows 6-10" in text
    assert any("percent" in g for g in report.guessed)
    assert any("altitude unit: m, from the values" in g for g in report.guessed)
    assert any("R0MEDIAN" in r for r in report.read)
    assert report.to_dict()["guessed"] == report.guessed


def test_km_image_with_cn2dh_and_a_header_saying_km(eso: dict, tmp_path: Path) -> None:
    # the 6 x 35 layout: altitudes in km in row 0, Cn2dh per further row, meaning in keywords
    h_km = np.asarray(eso["heights_m"]) / 1000
    j = np.array([j_closed_form(eso["profiles"][k]["fractions_percent"],
                                eso["profiles"][k]["r0_m"]) for k in KEYS])
    hdu = fits.PrimaryHDU(np.vstack([h_km, j]).astype(np.float32))
    hdu.header["1STVEC"] = "altitude in km (zenith)"
    for n, k in zip(("2ND", "3RD", "4TH", "5TH", "6TH"), KEYS, strict=True):
        hdu.header[f"{n}VEC"] = f"{k} cn2/h profile"
    for k, s in zip(("P10", "P25", "P50", "P75", "P90"), (0.5, 0.6, 0.7, 0.9, 1.1), strict=True):
        hdu.header[f"{k}SEE"] = str(s)
    ps, report = read_profiles(write(hdu, tmp_path / "km.fits"))
    np.testing.assert_allclose(ps.heights_m, h_km.astype(np.float32) * 1000.0, rtol=1e-7)
    np.testing.assert_allclose(ps.cn2dh, j, rtol=1e-6)  # float32 in the file
    assert ps.ids.tolist() == ["P10", "P25", "P50", "P75", "P90"]
    assert "altitude unit: km (header keyword 1STVEC)" in report.read
    assert ps.wind_speed_m_s is None
    # the seeing keywords do not match these profiles' seeing (0.98 lambda / r0): said
    assert any("differ from the seeing of the Cn2dh values" in i for i in report.ignored)
    for k, key in zip(KEYS, ("P10SEE", "P25SEE", "P50SEE", "P75SEE", "P90SEE"), strict=True):
        hdu.header[key] = str(0.98 * 500e-9 / eso["profiles"][k]["r0_m"] * 180 * 3600 / math.pi)
    _, report = read_profiles(write(hdu, tmp_path / "km2.fits"))
    assert any("agree with the seeing of the Cn2dh values" in r for r in report.read)


def test_km_guessed_from_values_and_transposed_image(eso: dict, tmp_path: Path) -> None:
    h_km = np.asarray(eso["heights_m"]) / 1000
    j = j_closed_form(eso["profiles"]["median"]["fractions_percent"], 0.157)
    img = np.column_stack([h_km, j, 2 * j])  # 35 x 3: altitudes in column 0
    ps, report = read_profiles(write(fits.PrimaryHDU(img), tmp_path / "t.fits"))
    np.testing.assert_allclose(ps.heights_m, eso["heights_m"], rtol=1e-15)
    np.testing.assert_allclose(ps.cn2dh, [j, 2 * j], rtol=0)
    assert any(g.startswith("altitudes: column 0") for g in report.guessed)
    assert any("km, from the values" in g for g in report.guessed)


def test_overrides(eso: dict, tmp_path: Path) -> None:
    hdu = eso_image(eso)
    for k in KEYS:
        del hdu.header[f"R0{k.upper()}"]
    path = write(hdu, tmp_path / "nor0.fits")
    with pytest.raises(ProfileFormatError, match="needs r0") as info:
        read_profiles(path)
    assert info.value.hdu == 0 and info.value.keyword == "R0"
    ps, report = read_profiles(path, image=ImageOptions(r0_m=(0.1,)))
    np.testing.assert_allclose(ps.parameters()["r0_m"], 0.1, rtol=1e-12)
    assert "r0: given" in report.read
    # the altitudes moved to row 3, fractions instead of percent, the unit stated
    data = hdu.data.copy()
    data = np.vstack([data[1:3] / 100, data[:1], data[3:6] / 100])
    path2 = write(fits.PrimaryHDU(data), tmp_path / "moved.fits")
    r0 = (0.157, 0.234, 0.178, 0.139, 0.097)
    opts = ImageOptions(altitude_row=2, altitude_unit="m", values="fractions", r0_m=r0)
    ps2, report2 = read_profiles(path2, image=opts)
    for i, k in enumerate(KEYS):
        np.testing.assert_allclose(ps2.cn2dh[i], j_closed_form(
            eso["profiles"][k]["fractions_percent"], r0[i]), rtol=1e-12)
    assert {"altitudes: row 2 (given)", "altitude unit: m (given)", "values: fractions (given)"} \
        <= set(report2.read)
    with pytest.raises(ValueError, match="FITS images only"):
        read_profiles(_csv(tmp_path), image=opts)
    with pytest.raises(ValueError, match="altitude_unit"):
        ImageOptions(altitude_unit="ft")
    with pytest.raises(ProfileFormatError, match="5 profiles"):
        read_profiles(path, image=ImageOptions(r0_m=(0.1, 0.2)))


def _csv(tmp_path: Path) -> Path:
    p = tmp_path / "x.csv"
    p.write_text("id,0,250\nA,1e-13,1e-14\n")
    return p


# --- hostile images: a clear error naming where, or a documented guess ------------------------


def _err(path: Path, match: str, **kw: object) -> ProfileFormatError:
    with pytest.raises(ProfileFormatError, match=match) as info:
        read_profiles(path)
    err = info.value
    assert err.file == str(path)
    for k, v in kw.items():
        assert getattr(err, k) == v, (k, getattr(err, k))
    return err


def test_header_km_over_values_in_metres(eso: dict, tmp_path: Path) -> None:
    hdu = eso_image(eso)
    hdu.header["ALTUNIT"] = "km"
    path = write(hdu, tmp_path / "km_over_m.fits")
    err = _err(path, "says the altitudes are in km, but they reach 26500", hdu=0,
               keyword="ALTUNIT")
    assert "ALTUNIT" in str(err) and "HDU 0" in str(err)
    ps, report = read_profiles(path, image=ImageOptions(altitude_unit="m"))
    assert ps.heights_m[-1] == 26500.0
    assert any("ALTUNIT says km: overridden" in i for i in report.ignored)


def test_wrong_shapes(eso: dict, tmp_path: Path) -> None:
    _err(write(fits.PrimaryHDU(np.arange(35.0)), tmp_path / "1d.fits"), "1-dimensional",
         hdu=0, keyword="NAXIS")
    _err(write(fits.PrimaryHDU(np.ones((3, 4, 5))), tmp_path / "3d.fits"), "3-dimensional",
         hdu=0, keyword="NAXIS")
    _err(write(fits.PrimaryHDU(np.array([eso["heights_m"]])), tmp_path / "one.fits"),
         "1-dimensional")  # a 1 x 35 image is a vector
    # altitudes neither in row 0 nor in column 0
    bad = np.array(eso_image(eso).data)[::-1]
    _err(write(fits.PrimaryHDU(bad), tmp_path / "rev.fits"), "neither row 0 nor column 0",
         hdu=0, row=0)
    # 10 rows: 5 profiles and only 4 wind rows: the 4 are reported, not read
    data = np.array(eso_image(eso).data)[:10]
    hdu = fits.PrimaryHDU(data)
    hdu.header.update(eso_image(eso).header["R0*"])
    ps, report = read_profiles(write(hdu, tmp_path / "10rows.fits"))
    assert len(ps) == 5 and ps.wind_speed_m_s is None
    assert sum("not a profile" in i for i in report.ignored) == 4
    # values that are none of the three kinds
    _err(write(fits.PrimaryHDU(np.vstack([eso["heights_m"], np.full(35, 7.0)])),
               tmp_path / "odd.fits"), "neither Cn2dh", hdu=0, row=1)


def test_nan_rows(eso: dict, tmp_path: Path) -> None:
    hdu = eso_image(eso)
    hdu.data[2] = np.nan  # the Q1 profile is missing
    hdu.data[7] = np.nan  # and its winds
    hdu.data[4, :2] = np.nan  # two bins of Q3
    ps, report = read_profiles(write(hdu, tmp_path / "nan.fits"))
    assert ps.ids.tolist() == ["MEDIAN", "Q2", "Q3", "Q4"]
    assert report.dropped == {"more than 10% of bins NaN": 1}
    assert report.n_nan_bins_zeroed == 2 and report.n_profiles_nan_zeroed == 1
    assert ps.cn2dh[2, :2].tolist() == [0.0, 0.0]
    hdu2 = eso_image(eso)
    hdu2.data[0, 3] = np.nan  # an altitude
    _err(write(hdu2, tmp_path / "nanalt.fits"), "entry 3 is nan", row=0)


def _sparse_image(path: Path, naxis1: int, naxis2: int, bitpix: int = -64) -> Path:
    """A header declaring the image, the data a hole in a sparse file (no memory, no disk)."""
    hdr = fits.Header()
    hdr["SIMPLE"] = True
    hdr["BITPIX"] = bitpix
    hdr["NAXIS"] = 2
    hdr["NAXIS1"] = naxis1
    hdr["NAXIS2"] = naxis2
    raw = hdr.tostring().encode()
    with open(path, "wb") as fh:
        fh.write(raw)
        fh.truncate(len(raw) + naxis1 * naxis2 * abs(bitpix) // 8)
    return path


def test_million_row_image_is_refused_before_reading(tmp_path: Path) -> None:
    path = _sparse_image(tmp_path / "big.fits", 35, 10**6)  # 280 MB declared
    err = _err(path, "more than the", hdu=0, keyword="NAXIS2")
    assert "NAXIS2 = 1000000" in str(err)
    # under the file limit (72 MB) but over the image limit (9e6 values)
    small = _sparse_image(tmp_path / "big2.fits", 9, 10**6)
    _err(small, "larger than the 8388608 values", hdu=0, keyword="NAXIS2")


def test_header_declaring_a_trillion_rows(tmp_path: Path) -> None:
    hdr = fits.Header()
    for k, v in (("SIMPLE", True), ("BITPIX", -64), ("NAXIS", 2), ("NAXIS1", 35),
                 ("NAXIS2", 999999999999)):
        hdr[k] = v
    path = tmp_path / "trillion.fits"
    path.write_bytes(hdr.tostring().encode() + b"\0" * 2880)
    err = _err(path, "declares 279999999999720 bytes", hdu=0, keyword="NAXIS2")
    assert "999999999999" in str(err)
    # the same after an honest primary HDU, in an extension
    ext = fits.Header()
    for k, v in (("XTENSION", "IMAGE"), ("BITPIX", 8), ("NAXIS", 2), ("NAXIS1", 10),
                 ("NAXIS2", 999999999999), ("PCOUNT", 0), ("GCOUNT", 1)):
        ext[k] = v
    buf = fits.HDUList([fits.PrimaryHDU()])
    path2 = tmp_path / "trillion_ext.fits"
    buf.writeto(path2)
    with open(path2, "ab") as fh:
        fh.write(ext.tostring().encode())
    _err(path2, "declares", hdu=1, keyword="NAXIS2")


def test_cut_short_and_garbage(eso: dict, tmp_path: Path) -> None:
    path = write(eso_image(eso), tmp_path / "full.fits")
    whole = path.read_bytes()
    cut = tmp_path / "cut.fits"
    cut.write_bytes(whole[:-3000])  # 3080 bytes of data, padded to 5760: 2760 left
    _err(cut, "data cut short", hdu=0)
    bad = tmp_path / "bitpix.fits"
    card = b"BITPIX  =                  -64"
    bad.write_bytes(whole.replace(card, card[:-1] + b"5"))
    _err(bad, "BITPIX -65", hdu=0, keyword="BITPIX")
    noend = tmp_path / "noend.fits"
    noend.write_bytes(b"SIMPLE  =                    T" + b" " * 2850 + b"X" * 2880 * 3)
    _err(noend, "cut short|END", hdu=0)


def _gzip_bomb(path: Path, header: bytes, expanded: int) -> Path:
    """``header`` then ``expanded`` zero bytes, gzip-compressed without ever holding them: one
    compressed member of 64 MiB of zeros, repeated (gzip streams may be concatenated)."""
    chunk = 64 * 2**20
    co = zlib.compressobj(9, zlib.DEFLATED, 31)
    member = co.compress(b"\0" * chunk) + co.flush()
    with open(path, "wb") as fh:
        fh.write(gzip.compress(header))
        for _ in range(expanded // chunk):
            fh.write(member)
    return path


def test_gzip_bomb_is_refused_without_decompressing_it(eso: dict, tmp_path: Path) -> None:
    # 8 GiB of zeros after a header declaring them: refused from the header
    hdr = fits.Header()
    for k, v in (("SIMPLE", True), ("BITPIX", 8), ("NAXIS", 2), ("NAXIS1", 2**17),
                 ("NAXIS2", 2**16)):
        hdr[k] = v
    bomb = _gzip_bomb(tmp_path / "bomb.fits.gz", hdr.tostring().encode(), 8 * 2**30)
    assert bomb.stat().st_size < 9 * 2**20  # an 8 MB file
    _err(bomb, f"more than the {MAX_FITS_BYTES} bytes", hdu=0)
    # a valid small image followed by 8 GiB of zeros: the image is read, the rest never is
    good = eso_image(eso)
    raw = fits.HDUList([good])
    tmp = tmp_path / "g.fits"
    raw.writeto(tmp)
    bomb2 = _gzip_bomb(tmp_path / "bomb2.fits.gz", tmp.read_bytes(), 8 * 2**30)
    ps, report = read_profiles(bomb2)
    assert len(ps) == 5
    assert any("not read" in i for i in report.ignored)
    assert any("gzip-compressed" in r for r in report.read)


def test_a_plain_gzip_fits_reads(eso: dict, tmp_path: Path) -> None:
    tmp = write(eso_image(eso), tmp_path / "e.fits")
    gz = tmp_path / "e.fits.gz"
    gz.write_bytes(gzip.compress(tmp.read_bytes()))
    a, _ = read_profiles(tmp)
    b, _ = read_profiles(gz)
    np.testing.assert_array_equal(a.cn2dh, b.cn2dh)


# --- the real file ----------------------------------------------------------------------------


def test_the_published_eso_file_gives_the_eso_reference_profiles(eso: dict) -> None:
    from tomoscope.fourier import tomographic_error

    ps, report = read_profiles(DATA / "cn2_eso_258292_2.fits")
    assert report.format == "fits-image" and (report.n_read, report.n_kept) == (5, 5)
    assert ps.ids.tolist() == ["MEDIAN", "Q1", "Q2", "Q3", "Q4"]
    par = ps.parameters()
    refs = [reference_profile(n) for n in ESO35_NAMES]
    for i, (k, ref) in enumerate(zip(KEYS, refs, strict=True)):
        p = eso["profiles"][k]
        assert par["r0_m"][i] == pytest.approx(p["r0_m"], rel=1e-12)
        frac = ps.cn2dh[i] / ps.cn2dh[i].sum()
        np.testing.assert_allclose(frac * 100, np.asarray(p["fractions_percent"])
                                   / np.sum(p["fractions_percent"]) * 100, rtol=1e-12)
        np.testing.assert_allclose(ps.cn2dh[i], ref.cn2dh, rtol=1e-12)
        np.testing.assert_array_equal(ps.heights_m, ref.heights_m)
    ours = tomographic_error(ps.heights_m, ps.cn2dh)
    theirs = tomographic_error(refs[0].heights_m, np.vstack([r.cn2dh for r in refs]))
    np.testing.assert_allclose(ours.total_nm, theirs.total_nm, rtol=1e-9)
    assert np.all(np.isfinite(ours.total_nm)) and np.all(ours.total_nm > 0)


# --- fuzz: mutated FITS files give a profile set or a ProfileFormatError, nothing else --------

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_ESO_BYTES = (DATA / "cn2_eso_258292_2.fits").read_bytes()


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(edits=st.lists(st.tuples(
    st.one_of(st.integers(0, 2879), st.integers(0, len(_ESO_BYTES) - 1)),  # header or anywhere
    st.one_of(st.binary(min_size=1, max_size=12),
              st.text("0123456789 =-+'.TFENDAXISBPR", min_size=1, max_size=12).map(str.encode))),
    min_size=1, max_size=6),
       cut=st.one_of(st.none(), st.integers(0, len(_ESO_BYTES))))
def test_fuzz_mutated_fits(tmp_path_factory: pytest.TempPathFactory,
                           edits: list[tuple[int, bytes]], cut: int | None) -> None:
    data = bytearray(_ESO_BYTES)
    for pos, b in edits:
        data[pos:pos + len(b)] = b
    if cut is not None:
        del data[cut:]
    path = tmp_path_factory.mktemp("fuzz") / "m.fits"
    path.write_bytes(bytes(data))
    try:
        ps, report = read_profiles(path)
    except ProfileFormatError as exc:
        assert exc.file == str(path)
    else:
        assert report.n_kept == len(ps) > 0
