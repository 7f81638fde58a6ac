"""``tomoscope generate`` and ``tomoscope import`` through their argument parsers."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest

from tomoscope.atmosphere import profile as prof
from tomoscope.atmosphere.formats import read_profiles
from tomoscope.atmosphere.generator import generate_paranal
from tomoscope.cli import generate as cli
from tomoscope.cli.main import CLIError


def run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="tomoscope")
    sub = parser.add_subparsers(dest="command")
    cli.register(sub)
    args = parser.parse_args(argv)
    return int(args.func(args))


@pytest.mark.parametrize(("name", "fmt"), [("g.fits", "tomoscope"), ("g.csv", "csv-wide")])
def test_generate_writes_the_generator_output(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                              name: str, fmt: str) -> None:
    # computed in blocks of 7 profiles (4 blocks, the last one short), written as the whole
    # database drawn in one go: the same profiles, bit for bit
    monkeypatch.setattr(cli.generator, "GENERATE_BLOCK", 7)
    out = tmp_path / name
    assert run(["generate", "--nights", "2", "--profiles", "25", "--seed", "9",
                "--out", str(out)]) == 0
    ps, report = read_profiles(out)
    assert report.format == fmt
    expected = generate_paranal(n_nights=2, n_profiles=25, seed=9)
    assert np.array_equal(ps.cn2dh, expected.cn2dh)
    assert ps.meta[["id", "time", "night"]].equals(expected.meta[["id", "time", "night"]])
    if fmt == "tomoscope":
        assert np.array_equal(ps.wind_speed_m_s, expected.wind_speed_m_s)


def test_generate_csv_on_stdout(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(cli.generator, "GENERATE_BLOCK", 4)  # two blocks, one header
    assert run(["generate", "--nights", "2", "--profiles-per-night", "3", "--seed", "1"]) == 0
    text = capsys.readouterr().out
    path = tmp_path / "s.csv"
    path.write_text(text)
    ps, _ = read_profiles(path)
    assert np.array_equal(ps.cn2dh, generate_paranal(n_nights=2, profiles_per_night=3,
                                                     seed=1).cn2dh)


def _sections(text: str) -> list[list[str]]:
    out: list[list[str]] = [[]]
    for line in text.splitlines():
        if line.strip():
            out[-1].append(line)
        else:
            out.append([])
    return [s for s in out if s]


def test_generate_report_is_an_aligned_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert run(["generate", "--nights", "5", "--profiles", "400", "--report", "--no-errors"]) == 0
    sections = _sections(capsys.readouterr().out)
    assert len(sections) == 3  # no error section without the engine
    lines = sections[0]
    assert lines[0].startswith("400 profiles, 5 nights")
    table = lines[1:]
    assert table[0].split() == ["quantity", "target", "generated", "ratio", "source"]
    assert len({len(line) for line in table}) == 1
    r0 = next(line for line in table if line.startswith("median r0 [m]"))
    assert r0.split()[3] == "0.157"
    assert any(line.startswith("layer 4 (10-17 km): median altitude") for line in table)
    # the two generators side by side, each column from its own generator's profiles
    from tomoscope.atmosphere.tiptop_model import generate_tiptop

    side = sections[2]
    assert side[0].split()[-2:] == ["Paranal", "TipTop"]
    assert len({len(line) for line in side}) == 1
    row = next(line for line in side if line.startswith("median theta0 [arcsec]")).split()
    for value, ps in zip(row[-2:], (generate_paranal(n_nights=5, n_profiles=400),
                                    generate_tiptop(n_nights=5, n_profiles=400)), strict=True):
        assert float(value) == pytest.approx(np.median(ps.parameters()["theta0_arcsec"]),
                                             rel=1e-3)


def test_generate_report_seeing_quartiles_beside_eso(capsys: pytest.CaptureFixture[str]) -> None:
    from tomoscope.atmosphere.calibration import seeing_quartile_bins
    from tomoscope.atmosphere.reference import reference_profile

    assert run(["generate", "--nights", "8", "--profiles", "800", "--seed", "4", "--report",
                "--no-errors"]) == 0
    quart = _sections(capsys.readouterr().out)[1]
    assert quart[0].split()[:2] == ["seeing", "quartile"]
    assert len({len(line) for line in quart}) == 1
    rows = {}
    name = ""
    for line in quart[2:]:
        head, _, rest = line.rpartition("  ESO  ") if "  ESO  " in line else ("", "", "")
        if head:
            name = head.strip()
            rows[(name, "ESO")] = [float(v) for v in rest.split()]
        else:
            rows[(name, "generated")] = [float(v) for v in line.split()[1:]]
    # ESO's own Q1-Q4, read independently from data/eso35.json
    q1, q4 = reference_profile("eso35-q1"), reference_profile("eso35-q4")
    eso_free = [p.cn2dh[p.heights_m >= 1000].sum() * 1e13 for p in (q1, q4)]
    assert rows[("free-atmosphere J [1e-13 m^1/3]", "ESO")][0] == pytest.approx(eso_free[0],
                                                                               abs=1e-3)
    assert rows[("free-atmosphere J [1e-13 m^1/3]", "ESO")][3] == pytest.approx(eso_free[1],
                                                                               abs=1e-3)
    assert rows[("r0 [m]", "ESO")][:4] == pytest.approx([0.234, 0.178, 0.139, 0.097], abs=1e-3)
    # The generated columns are the quartile-bin means of the generated profiles.
    ps = generate_paranal(n_nights=8, n_profiles=800, seed=4)
    bins = seeing_quartile_bins(ps)
    for k in range(4):
        mean = ps.cn2dh[bins == k].mean(axis=0)
        free = mean[ps.heights_m >= 1000].sum() * 1e13
        below1 = mean[ps.heights_m < 1000].sum() / mean.sum()
        assert rows[("free-atmosphere J [1e-13 m^1/3]", "generated")][k] == pytest.approx(
            free, abs=1e-3)
        assert rows[("share below 1 km", "generated")][k] == pytest.approx(below1, abs=1e-3)
        # the ESO-altitude compression keeps θ0 (Σ J h^5/3 per slab)
        assert rows[("theta0 [arcsec]", "generated")][k] == pytest.approx(
            float(prof.theta0_arcsec(mean, ps.heights_m)), abs=1e-3)


@pytest.mark.slow
def test_generate_report_error_structure(capsys: pytest.CaptureFixture[str]) -> None:
    from scipy.stats import spearmanr

    from tomoscope.fourier import tomographic_error

    assert run(["generate", "--nights", "3", "--profiles", "150", "--seed", "2",
                "--report"]) == 0
    errs = _sections(capsys.readouterr().out)[2]
    assert errs[0].split() == ["tomographic", "error", "[nm]", "1'", "2'", "4'"]
    ps = generate_paranal(n_nights=3, n_profiles=150, seed=2)
    e = tomographic_error(ps.heights_m, ps.cn2dh, asterisms_arcmin=np.array([1.0, 2.0, 4.0]))
    med = [float(v) for v in errs[2].split()[1:]]
    assert med == pytest.approx(np.median(e.total_nm, axis=0).tolist(), abs=0.06)
    th = ps.parameters()["theta0_arcsec"]
    line = next(x for x in errs if x.strip().startswith("theta0"))
    assert float(line.split()[-1]) == pytest.approx(spearmanr(th, e.total_nm[:, 1])[0],
                                                    abs=6e-4)
    assert any("within ±2 % of the medians" in x for x in errs)
    assert any(x.strip().startswith("eso35-q4") for x in errs)


def test_generate_tiptop_model(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from tomoscope.atmosphere.tiptop_model import generate_tiptop

    out = tmp_path / "t.fits"
    assert run(["generate", "--model", "tiptop", "--nights", "2", "--profiles", "40",
                "--seed", "3", "--out", str(out)]) == 0
    ps, _ = read_profiles(out)
    expected = generate_tiptop(n_nights=2, n_profiles=40, seed=3)
    np.testing.assert_allclose(ps.cn2dh, expected.cn2dh, rtol=1e-12)
    assert run(["generate", "--model", "tiptop", "--nights", "2", "--profiles", "40",
                "--report", "--no-errors"]) == 0
    text = capsys.readouterr().out
    assert "TipTop model" in text.splitlines()[0]
    assert "layer 4 (10-17 km)" not in text  # no thin-layer truth for this model


def test_generate_bad_options_are_cli_errors() -> None:
    with pytest.raises(CLIError, match="n_profiles"):
        run(["generate", "--nights", "10", "--profiles", "3"])
    with pytest.raises(CLIError, match="n_nights"):
        run(["generate", "--nights", "0", "--report"])
    with pytest.raises(CLIError, match="--no-errors"):
        run(["generate", "--nights", "2", "--no-errors"])
    with pytest.raises(CLIError, match="heights_m|n_profiles"):
        run(["generate", "--model", "tiptop", "--nights", "10", "--profiles", "3"])
    with pytest.raises(SystemExit) as exc:
        run(["generate", "--model", "p3"])
    assert exc.value.code == 2


def test_generate_refuses_a_file_for_many_nights_before_generating(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def never(**_: object) -> None:
        raise AssertionError("generated before the output path was checked")

    monkeypatch.setattr(cli.generator, "paranal_sample", never)
    with pytest.raises(CLIError, match="--out: 800 nights need a directory"):
        run(["generate", "--nights", "800", "--format", "scidar", "--out",
             str(tmp_path / "arch.txt")])
    with pytest.raises(CLIError, match="--out: 40 profiles need a directory"):
        run(["generate", "--nights", "2", "--profiles", "40", "--out", str(tmp_path / "p.ini")])
    assert not any(tmp_path.iterdir())


def test_import_prints_report_and_converts(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / "in.csv"
    src.write_text("id,0,250\nA,1e-13,nan\nB,0,0\nC,2e-13,1e-14\n")
    out = tmp_path / "out.fits"
    assert run(["import", str(src), "--out", str(out), "--max-nan-fraction", "0.5"]) == 0
    text = capsys.readouterr().out
    assert "profiles read: 3, kept: 2, dropped: 1" in text
    assert "dropped, zero total turbulence: 1" in text
    assert "NaN bins set to 0: 1" in text
    ps, _ = read_profiles(out)
    assert ps.meta["id"].tolist() == ["A", "C"]


def test_import_errors_name_file_row_column(tmp_path: Path) -> None:
    src = tmp_path / "bad.csv"
    src.write_text("id,0,250\nA,1e-13,what\n")
    with pytest.raises(CLIError) as info:
        run(["import", str(src)])
    msg = str(info.value)
    assert str(src) in msg and "row 2" in msg and "column 250" in msg
    assert "\n" not in msg
    with pytest.raises(CLIError, match="max-nan-fraction"):
        run(["import", str(src), "--max-nan-fraction", "2"])


def test_registered_in_the_tomoscope_command(capsys: pytest.CaptureFixture[str]) -> None:
    from tomoscope.cli import main

    assert "tomoscope.cli.generate" in main.SUBCOMMAND_MODULES
    parser = main.build_parser("generate")
    with pytest.raises(SystemExit):
        parser.parse_args(["generate", "--help"])
    assert "--report" in capsys.readouterr().out


@pytest.mark.slow
def test_generate_calibrate_prints_the_shipped_constants(capsys: pytest.CaptureFixture[str]
                                                         ) -> None:
    # The full calibration from the shipped constants: every target met on the first sample,
    # and every printed constant is the shipped one.
    assert run(["generate", "--calibrate"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("every target met after 1 calibration samples")
    pairs = [line.split("  (shipped ") for line in lines if "(shipped " in line]
    assert len(pairs) == 10  # 7 Paranal constants, 3 of TipTop's law
    for fitted, shipped in pairs:
        assert fitted.split(" = ")[1] == shipped.removesuffix(")"), fitted
