"""Profile file readers and writers: round trips, broken files, the NaN/zero policy, atomicity."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from astropy.io import fits
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tomoscope.atmosphere.formats import (
    ImportReport,
    ProfileFormatError,
    ReadLimits,
    atomic_open,
    csv_wide_text,
    detect_format,
    read_profiles,
    write_profiles,
)
from tomoscope.atmosphere.generator import generate_paranal
from tomoscope.atmosphere.profileset import ProfileSet


@pytest.fixture(scope="module")
def sample() -> ProfileSet:
    return generate_paranal(n_nights=3, n_profiles=45, seed=4)


def _same_profiles(a: ProfileSet, b: ProfileSet, meta: tuple[str, ...] = ("id", "time", "night"),
                   wind: bool = True) -> None:
    assert np.array_equal(a.heights_m, b.heights_m)
    assert np.array_equal(a.cn2dh, b.cn2dh)  # bit for bit: writers use round-trip repr / float64
    for col in meta:
        assert a.meta[col].tolist() == b.meta[col].tolist(), col
    if wind:
        assert a.wind_speed_m_s is not None and b.wind_speed_m_s is not None
        assert np.array_equal(a.wind_speed_m_s, b.wind_speed_m_s)


# --- round trips -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("fmt", "name", "wind", "meta"),
    [
        ("csv-wide", "p.csv", False, ("id", "time", "night")),
        ("csv-long", "p.csv", True, ("id", "time", "night")),
        ("fits-table", "p.fits", True, ("id", "time", "night", "source")),
        ("tomoscope", "p.fits", True, ("id", "time", "night", "source")),
    ],
)
def test_round_trip(sample: ProfileSet, tmp_path: Path, fmt: str, name: str, wind: bool,
                    meta: tuple[str, ...]) -> None:
    path = tmp_path / name
    assert write_profiles(sample, path, fmt) == [path]
    assert detect_format(path) == fmt
    back, report = read_profiles(path)
    _same_profiles(sample, back, meta, wind)
    assert report.format == fmt
    assert (report.n_read, report.n_kept, report.n_dropped) == (45, 45, 0)
    assert report.n_nan_bins_zeroed == 0
    # Explicit format names, and the generic aliases, read the same.
    alias = "csv" if fmt.startswith("csv") else "fits"
    for f in (fmt, alias):
        again, _ = read_profiles(path, f)
        assert np.array_equal(again.cn2dh, sample.cn2dh)


def test_round_trip_scidar_nights(sample: ProfileSet, tmp_path: Path) -> None:
    out = tmp_path / "nights"
    out.mkdir()
    files = write_profiles(sample, out, "scidar")
    assert [f.name for f in files] == [f"{n}.txt" for n in sample.meta["night"].unique()]
    back, report = read_profiles(out)
    _same_profiles(sample, back, ("time", "night"))
    assert report.n_read == report.n_kept == 45
    # The Stereo-SCIDAR rows carry no id: ids are the night and the row.
    assert back.meta["id"].iloc[0] == f"{sample.meta['night'].iloc[0]}-0001"
    # One night alone goes to a plain file; several nights need a directory.
    one = sample.subset(np.flatnonzero(sample.meta["night"] == sample.meta["night"].iloc[0]))
    single = tmp_path / "one.dat"
    write_profiles(one, single, "scidar")
    back1, _ = read_profiles(single)
    _same_profiles(one, back1, ("time", "night"))
    with pytest.raises(ValueError, match="path"):
        write_profiles(sample, tmp_path / "all.txt", "scidar")


def test_scidar_leading_columns_are_the_parameters(sample: ProfileSet, tmp_path: Path) -> None:
    one = sample.subset(np.arange(3))
    path = tmp_path / "2016-04-20.txt"
    write_profiles(one, path, "scidar")
    rows = [ln.split() for ln in path.read_text().splitlines() if not ln.startswith("#")]
    par = one.parameters()
    assert len(rows[0]) == 6 + 4 * 100
    assert float(rows[0][1]) == pytest.approx(par["r0_m"].iloc[0])
    assert float(rows[0][4]) == pytest.approx(par["theta0_arcsec"].iloc[0])
    assert float(rows[0][3]) == pytest.approx(par["tau0_ms"].iloc[0] / 1e3)


def test_writer_format_from_extension_and_csv_text(sample: ProfileSet, tmp_path: Path) -> None:
    write_profiles(sample, tmp_path / "a.csv")
    write_profiles(sample, tmp_path / "a.fits")
    assert detect_format(tmp_path / "a.csv") == "csv-wide"
    assert detect_format(tmp_path / "a.fits") == "tomoscope"
    text = csv_wide_text(sample)
    assert text == (tmp_path / "a.csv").read_text()
    header = text.splitlines()[0].split(",")
    assert header[:4] == ["id", "time", "night", "0"] and header[-1] == "24750"
    with pytest.raises(ValueError, match="format"):
        write_profiles(sample, tmp_path / "a.xyz", "parquet")


def test_wide_csv_without_meta_columns_and_unsorted_altitudes(tmp_path: Path) -> None:
    # The minimal `export profiles` shape: id then altitudes, here given out of order.
    path = tmp_path / "x.csv"
    path.write_text("id,1000,0,500\nA,1e-14,2e-13,3e-14\nB,2e-14,1e-13,0\n")
    ps, report = read_profiles(path)
    assert ps.heights_m.tolist() == [0.0, 500.0, 1000.0]
    assert ps.cn2dh[0].tolist() == [2e-13, 3e-14, 1e-14]
    assert ps.meta["source"].tolist() == ["x.csv", "x.csv"]
    assert ps.meta["time"].tolist() == ["", ""]
    assert report.n_zero_bins == 1


def test_times_are_normalised_to_utc(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    path.write_text("id,time,0,250\nA,2017-03-05T02:10:00-03:00,1e-13,1e-14\n"
                    "B,2017-03-05 06:00:00,1e-13,1e-14\n")
    ps, _ = read_profiles(path)
    assert ps.meta["time"].tolist() == ["2017-03-05T05:10:00Z", "2017-03-05T06:00:00Z"]
    # The night is the local evening's date: both belong to the night starting on 4 March.
    assert ps.meta["night"].tolist() == ["2017-03-04", "2017-03-04"]


def test_fits_table_heights_from_header(tmp_path: Path) -> None:
    j = np.array([[1e-13, 2e-14, 3e-15], [2e-13, 1e-14, 0.0]])
    for keywords in ({"HSTART": 0.0, "HSTEP": 500.0},
                     {"HEIGHT1": 0.0, "HEIGHT2": 500.0, "HEIGHT3": 1000.0}):
        hdu = fits.BinTableHDU.from_columns([fits.Column(name="CN2DH", format="3D", array=j)])
        for k, v in keywords.items():
            hdu.header[k] = v
        path = tmp_path / "h.fits"
        fits.HDUList([fits.PrimaryHDU(), hdu]).writeto(path, overwrite=True)
        ps, report = read_profiles(path)
        assert ps.heights_m.tolist() == [0.0, 500.0, 1000.0]
        assert np.array_equal(ps.cn2dh, j)
        assert report.format == "fits-table"
        assert ps.meta["id"].tolist() == ["00001", "00002"]


# --- the NaN / zero policy -------------------------------------------------------------------


def _wide(path: Path, rows: list[list[str]], n_bins: int = 20) -> Path:
    header = ",".join(["id"] + [str(250 * k) for k in range(n_bins)])
    path.write_text(header + "\n" + "\n".join(",".join(r) for r in rows) + "\n")
    return path


def test_nan_and_zero_policy_is_counted(tmp_path: Path) -> None:
    good = ["1e-14"] * 20
    two_nan = ["1e-14"] * 18 + ["nan", ""]  # an empty cell is a NaN too
    half_nan = ["1e-14"] * 10 + ["NaN"] * 10
    zeros = ["0"] * 20
    some_zero = ["0"] * 5 + ["1e-14"] * 15
    path = _wide(tmp_path / "p.csv", [["A", *good], ["B", *two_nan], ["C", *half_nan],
                                      ["D", *zeros], ["E", *some_zero]])
    ps, report = read_profiles(path)
    assert ps.meta["id"].tolist() == ["A", "B", "E"]
    assert (report.n_read, report.n_kept, report.n_dropped) == (5, 3, 2)
    assert report.dropped == {"more than 10% of bins NaN": 1, "zero total turbulence": 1}
    assert report.n_nan_bins_zeroed == 2 and report.n_profiles_nan_zeroed == 1
    assert report.n_zero_bins == 5
    assert ps.cn2dh[1, -2:].tolist() == [0.0, 0.0]
    d = report.to_dict()
    assert d["n_dropped"] == 2 and d["dropped"]["zero total turbulence"] == 1
    assert "dropped, zero total turbulence: 1" in report.summary()
    # A looser policy keeps the half-NaN profile, zeroing its NaN bins.
    ps2, report2 = read_profiles(path, max_nan_fraction=0.5)
    assert ps2.meta["id"].tolist() == ["A", "B", "C", "E"]
    assert report2.n_nan_bins_zeroed == 12


def test_nothing_usable_is_an_error(tmp_path: Path) -> None:
    path = _wide(tmp_path / "p.csv", [["A", *(["0"] * 20)], ["B", *(["nan"] * 20)]])
    with pytest.raises(ProfileFormatError, match="no usable profile"):
        read_profiles(path)


def test_scidar_nan_winds_and_bins(tmp_path: Path) -> None:
    def row(time: str, cn2: list[str], ws: str = "5") -> str:
        bins = " ".join(f"{250 * k} {c} {ws} 90" for k, c in enumerate(cn2))
        return f"{time} 0.15 0.66 0.004 1.8 0.1 {bins}"

    path = tmp_path / "night_2018-04-27.txt"
    lines = [
        "# Stereo-SCIDAR Paranal",
        row("2018-04-27T23:59:01", ["1e-13"] * 20),
        row("2018-04-28T00:01:02", ["1e-13"] * 19 + ["nan"], ws="nan"),
        row("2018-04-28T00:03:03", ["0"] * 20),
    ]
    path.write_text("\n".join(lines) + "\n")
    ps, report = read_profiles(path)
    assert report.format == "scidar"
    assert len(ps) == 2 and report.dropped == {"zero total turbulence": 1}
    assert ps.meta["night"].tolist() == ["2018-04-27", "2018-04-27"]
    assert report.n_nan_bins_zeroed == 1 and report.n_nan_wind == 20
    assert ps.wind_speed_m_s is not None and np.isnan(ps.wind_speed_m_s[1]).all()
    par = ps.parameters()
    assert par["tau0_ms"].isna().all()  # one profile without winds: τ0 unknown, not invented


def test_scidar_vectorised_reader_equals_the_per_row_reader(tmp_path: Path) -> None:
    """The reader that parses a night at once gives what the row-by-row reader gives, on the
    spellings the row-by-row reader accepts (commas, tabs, runs of spaces, NA words, a header,
    comments, CRLF, times with offsets), and declines a row it would read otherwise."""
    from tomoscope.atmosphere.formats import scidar
    from tomoscope.atmosphere.formats.text import _read_text

    lead = "2018-01-02T01:00:00+02:00 0.15 0.66 0.004 1.8 nan"
    lines = ["time r0 seeing tau0 theta0 s", "# comment",
             f"{lead} 0 1e-13 5 NaN 250.0 1.5e-14 NA 90",
             f"{lead.replace('01:00', '01:02')},0,2E-13,\t+5,-nan   250, 0.0, null, Infinity",
             "", f"  {lead.replace('01:00', '01:04')} 0 3e-13 n/a 1 250 .5e-14 5. None"]
    p = tmp_path / "night.txt"
    p.write_bytes(("\r\n".join(lines) + "\r\n").encode())
    rows = scidar._profile_lines(_read_text(p))
    limits = ReadLimits()
    fast, slow = scidar._read_scidar_vectorised(p, rows, limits), scidar._read_scidar_rows(
        p, rows, limits)
    assert fast is not None
    for name in ("heights_m", "cn2dh", "wind_speed_m_s", "rows"):
        assert np.array_equal(getattr(fast, name), getattr(slow, name), equal_nan=True), name
    assert fast.meta.equals(slow.meta) and fast.columns == slow.columns
    assert fast.meta["night"].tolist() == ["2018-01-01"] * 3  # 23:00 UTC, from the time
    # a short row, an underscore number (Python reads it, pandas does not), a non-ASCII space:
    # left to the per-row reader
    for bad in (rows[0][1].rsplit(" ", 1)[0], rows[0][1].replace("0.15", "0_15"),
                rows[0][1].replace(" 0.66", "\u00a00.66")):
        assert scidar._read_scidar_vectorised(p, [rows[0], (9, bad)], limits) is None


def test_wide_csv_cells_read_at_once_as_row_by_row(tmp_path: Path) -> None:
    """The cells of a wide CSV are parsed in blocks; what the block parser does not read as
    Python does (spaces, NA words in any case, a quoted cell) reads as row by row, and the
    first error is still the first in the file."""
    p = tmp_path / "w.csv"
    p.write_text('id,0,250,500\na, 1e-13 ,NA,nan\nb,"2e-13",None,0x\nc,1,2\n')
    with pytest.raises(ProfileFormatError, match="not a number: '0x'") as info:
        read_profiles(p)
    assert (info.value.row, info.value.column) == (3, "500")
    p.write_text('id,0,250,500\na, 1e-13 ,NA,nan\nb,"2e-13",None,Null\nc,1e-13,,2E-14\n')
    ps, report = read_profiles(p, max_nan_fraction=1.0)
    assert np.array_equal(ps.cn2dh, [[1e-13, 0, 0], [2e-13, 0, 0], [1e-13, 0, 2e-14]])
    assert report.n_nan_bins_zeroed == 5


def test_scidar_folder_read_by_processes_equals_the_read_here(
        sample: ProfileSet, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from tomoscope.atmosphere.formats import scidar

    folder = tmp_path / "nights"
    folder.mkdir()
    write_profiles(sample, folder, "scidar")
    here, report_here = read_profiles(folder)
    monkeypatch.setattr(scidar, "POOL_MIN_BYTES", 0)
    assert scidar.read_workers(sorted(folder.iterdir())) == min(
        len(os.sched_getaffinity(0)), 3)
    pooled, report_pooled = read_profiles(folder)
    _same_profiles(pooled, here, ("id", "time", "night", "source"))
    assert report_pooled.to_dict() == report_here.to_dict()
    # the first broken night in the order of the files is the one named, as read in order
    nights = sorted(folder.iterdir())
    for k in (1, 2):
        text = nights[k].read_text().splitlines()
        fields = text[k].split(" ")
        text[k] = " ".join([fields[0], "bad", *fields[2:]])
        nights[k].write_text("\n".join(text) + "\n")
    with pytest.raises(ProfileFormatError, match="not a number: 'bad'") as info:
        read_profiles(folder)
    err = info.value
    assert (err.file, err.row, err.column) == (str(nights[1]), 2, "2 (r0)")


# --- broken files ----------------------------------------------------------------------------


def _expect(path: Path, row: int | None, column: str | None, match: str) -> ProfileFormatError:
    with pytest.raises(ProfileFormatError, match=match) as info:
        read_profiles(path)
    err = info.value
    assert err.file == str(path) and str(path) in str(err)
    assert err.row == row and err.column == column
    if row is not None:
        assert f"row {row}" in str(err)
    if column is not None:
        assert f"column {column}" in str(err)
    return err


def test_broken_wide_csv(tmp_path: Path) -> None:
    p = tmp_path / "b.csv"
    good = ",".join(["1e-14"] * 3)
    p.write_text(f"id,0,250,500\nA,{good}\nB,1e-14,oops,1e-14\n")
    _expect(p, 3, "250", "not a number")
    p.write_text(f"id,0,250,500\nA,{good}\nB,1e-14,1e-14\n")
    _expect(p, 3, "500", "3 fields")
    p.write_text(f"id,0,abc,500\nA,{good}\n")
    _expect(p, 1, "abc", "not a number")
    p.write_text(f"id,0,250,250.0\nA,{good}\n")
    _expect(p, 1, "250.0", "duplicate altitude")
    p.write_text(f"id,0,250,500\nA,{good}\nB,1e-14,-2e-14,1e-14\n")
    _expect(p, 3, "250", "negative")
    p.write_text(f"id,0,250,500\nA,{good}\n\n# comment\nA,{good}\n")
    _expect(p, 5, "id", "duplicate profile id")
    p.write_text(f"id,time,0,250,500\nA,2018-01-01T00:00:00Z,{good}\nB,yesterday,{good}\n")
    _expect(p, 3, "time", "ISO-8601")
    p.write_text(f"id,0,-250,500\nA,{good}\n")
    _expect(p, None, "-250", "altitude")
    p.write_text(f"id,0,250,1e999\nA,{good}\n")
    _expect(p, None, "1e999", "finite")
    p.write_text(f"id,0,250,500\nA,{good}\nB,1e-14,inf,1e-14\n")
    _expect(p, 3, "250", "infinite")
    p.write_text("name,0,250\nA,1e-14,1e-14\n")
    _expect(p, 1, "name", "no 'id' column")
    p.write_bytes(b"id,0,250\nA,1e-14,\xff\xfe\n")
    _expect(p, 2, None, "UTF-8")


def test_broken_long_csv(tmp_path: Path) -> None:
    p = tmp_path / "l.csv"
    p.write_text("id,height_m,cn2dh\nA,0,1e-13\nA,250,1e-14\nA,250,2e-14\n")
    _expect(p, 4, "height_m", "repeated")
    p.write_text("id,height_m,cn2dh\nA,0,1e-13\nA,250,1e-14\nB,0,1e-13\nB,500,1e-14\n")
    _expect(p, 5, "height_m", "not on the grid")
    p.write_text("id,height_m,cn2dh\nA,0,1e-13\nA,250,x\n")
    _expect(p, 3, "cn2dh", "not a number")


def test_broken_scidar(tmp_path: Path) -> None:
    p = tmp_path / "2018-01-02.txt"
    lead = "2018-01-02T01:00:00 0.15 0.66 0.004 1.8 0.1"
    p.write_text(f"{lead} 0 1e-13 5 90 250 1e-14 5 90\n{lead} 0 1e-13 5 90 250 1e-14 5\n")
    err = _expect(p, 2, "14 (wind direction of bin 2)", "13 fields")
    assert "4 per altitude bin" in str(err)
    p.write_text(f"{lead} 0 1e-13 5 90 250 1e-14 5 90\n{lead} 0 1e-13 5 90 500 1e-14 5 90\n")
    _expect(p, 2, "11 (altitude of bin 2)", "differs")
    p.write_text(f"{lead} 0 1e-13 5 90 250 1e-14 5 90\n{lead} 0 1e-13 5 90 250 bad 5 90\n")
    _expect(p, 2, "12 (Cn2dh of bin 2)", "not a number")
    p.write_text(f"#c\n\n{lead} 0 1e-13 5 90 250 -1e-14 5 90\n")
    _expect(p, 3, "12 (Cn2dh of bin 2)", "negative")
    p.write_text(f"{lead.replace('0.66', 'fast')} 0 1e-13 5 90\n")
    _expect(p, 1, "3 (seeing)", "not a number")


def test_broken_fits(tmp_path: Path, sample: ProfileSet) -> None:
    p = tmp_path / "f.fits"
    hdu = fits.BinTableHDU.from_columns([fits.Column(name="X", format="D", array=[1.0])])
    fits.HDUList([fits.PrimaryHDU(), hdu]).writeto(p)
    _expect(p, None, "CN2DH", "no CN2DH column")
    write_profiles(sample, p, "tomoscope")
    with fits.open(p, mode="update") as hdul:
        hdul[0].header["FMTVER"] = 99
    _expect(p, None, "FMTVER", "version 99")
    p.write_bytes(b"SIMPLE  = garbage" + b" " * 100)
    _expect(p, None, None, "header cut short")
    _expect(tmp_path / "missing.csv", None, None, "no such file")


# --- atomic writes ---------------------------------------------------------------------------


def test_failed_write_leaves_old_file_and_no_temporary(sample: ProfileSet, tmp_path: Path) -> None:
    target = tmp_path / "p.csv"
    target.write_text("old content\n")
    with pytest.raises(RuntimeError), atomic_open(target) as fh:
        fh.write(b"half a file")
        raise RuntimeError("disk full")
    assert target.read_text() == "old content\n"
    assert sorted(os.listdir(tmp_path)) == ["p.csv"]
    # A writer that fails on the data (a profile without time in Stereo-SCIDAR) writes nothing.
    broken = sample.subset(np.arange(3))
    broken.meta.loc[1, "time"] = ""
    with pytest.raises(ValueError, match="time"):
        write_profiles(broken, tmp_path / "2016-04-20.txt", "scidar")
    assert sorted(os.listdir(tmp_path)) == ["p.csv"]


def test_import_report_merge() -> None:
    a = ImportReport("a", "scidar", 3, 2, {"zero total turbulence": 1}, 4, 1, 0, 0)
    b = ImportReport("b", "scidar", 5, 5, {}, 1, 1, 2, 3)
    a.merge(b)
    assert (a.n_read, a.n_kept, a.n_dropped, a.n_nan_bins_zeroed, a.n_zero_bins) == (8, 7, 1, 5, 2)


# --- fuzz --------------------------------------------------------------------------------------


def _read_garbage(data: bytes, suffix: str) -> None:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / f"fuzz{suffix}"
        p.write_bytes(data)
        try:
            ps, report = read_profiles(p)
        except ProfileFormatError as exc:
            assert exc.file == str(p)
        else:
            assert isinstance(ps, ProfileSet) and report.n_kept == len(ps)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=400))
def test_fuzz_any_bytes_give_a_format_error(data: bytes) -> None:
    _read_garbage(data, ".csv")


_cell = st.one_of(
    st.sampled_from(["", "nan", "0", "1e-14", "-1e-14", "inf", "x", "1e999", " 2e-13 ", '"'
                     , "2018-01-01T00:00:00Z", "A", ",", "\n"]),
    st.text(max_size=6),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    header=st.lists(st.one_of(st.sampled_from(["id", "time", "night", "0", "250", "500",
                                               "height_m", "cn2dh", "-1", "abc"]),
                              st.text(max_size=5)), min_size=1, max_size=6),
    rows=st.lists(st.lists(_cell, max_size=7), max_size=6),
)
def test_fuzz_csv_like_text_gives_a_format_error(header: list[str], rows: list[list[str]]) -> None:
    text = ",".join(header) + "\n" + "\n".join(",".join(r) for r in rows)
    _read_garbage(text.encode("utf-8", errors="surrogatepass"), ".csv")
    _read_garbage(text.encode("utf-8", errors="surrogatepass"), ".txt")


def test_pandas_reads_the_wide_csv(sample: ProfileSet, tmp_path: Path) -> None:
    # The wide CSV is plain CSV: an independent reader gets the same numbers.
    path = tmp_path / "w.csv"
    write_profiles(sample, path, "csv-wide")
    df = pd.read_csv(path)
    assert df["id"].tolist() == sample.meta["id"].tolist()
    assert np.array_equal(df.iloc[:, 3:].to_numpy(), sample.cn2dh)
    assert [float(c) for c in df.columns[3:]] == sample.heights_m.tolist()
