"""``tomoscope generate`` and ``tomoscope import`` through their argument parsers."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest

from tomoscope.atmosphere.generator import generate_paranal
from tomoscope.atmosphere.io import read_profiles
from tomoscope.cli import generate as cli
from tomoscope.cli.main import CLIError


def run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="tomoscope")
    sub = parser.add_subparsers(dest="command")
    cli.register(sub)
    args = parser.parse_args(argv)
    return int(args.func(args))


def test_generate_writes_the_generator_output(tmp_path: Path) -> None:
    out = tmp_path / "g.fits"
    assert run(["generate", "--nights", "2", "--profiles", "25", "--seed", "9",
                "--out", str(out)]) == 0
    ps, report = read_profiles(out)
    assert report.format == "tomoscope"
    expected = generate_paranal(n_nights=2, n_profiles=25, seed=9)
    assert np.array_equal(ps.cn2dh, expected.cn2dh)
    assert ps.meta["id"].tolist() == expected.meta["id"].tolist()


def test_generate_csv_on_stdout(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert run(["generate", "--nights", "2", "--profiles-per-night", "3", "--seed", "1"]) == 0
    text = capsys.readouterr().out
    path = tmp_path / "s.csv"
    path.write_text(text)
    ps, _ = read_profiles(path)
    assert np.array_equal(ps.cn2dh, generate_paranal(n_nights=2, profiles_per_night=3,
                                                     seed=1).cn2dh)


def test_generate_report_is_an_aligned_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert run(["generate", "--nights", "5", "--profiles", "400", "--report"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("400 profiles, 5 nights")
    table = lines[1:]
    assert table[0].split() == ["quantity", "target", "generated", "ratio"]
    assert len({len(line) for line in table}) == 1
    r0 = next(line for line in table if line.startswith("median r0 [m]"))
    assert r0.split()[3] == "0.157"
    assert any(line.startswith("layer 4 (10-17 km): median altitude") for line in table)


def test_generate_bad_options_are_cli_errors() -> None:
    with pytest.raises(CLIError, match="n_profiles"):
        run(["generate", "--nights", "10", "--profiles", "3"])
    with pytest.raises(CLIError, match="n_nights"):
        run(["generate", "--nights", "0", "--report"])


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
    parser = main.build_parser()
    with pytest.raises(SystemExit):
        parser.parse_args(["generate", "--help"])
    assert "--report" in capsys.readouterr().out
