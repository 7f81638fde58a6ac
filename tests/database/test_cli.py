"""``tomoscope build`` and ``tomoscope export``: the command contract of docs/design.md#requests."""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tomoscope.atmosphere.formats import read_profiles, write_profiles
from tomoscope.cli.export import altitude_label, asterism_label
from tomoscope.cli.main import main
from tomoscope.database.build import build_database
from tomoscope.database.store import load_database, save_database
from tomoscope.fourier import SystemConfig

TABLE_COLUMNS = ["id", "time", "night", "r0_m", "theta0_arcsec", "heff_m", "gl_fraction"]


@pytest.fixture(scope="module")
def profile_csv(tmp_path_factory: pytest.TempPathFactory, make_small_profiles) -> Path:
    path = tmp_path_factory.mktemp("cli") / "profiles.csv"
    write_profiles(make_small_profiles(30, 2, seed=21), path, "csv-wide")
    return path


def run_cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


def test_build_from_a_file_matches_build_database(tmp_path: Path, profile_csv: Path,
                                                  capsys) -> None:
    system_file = tmp_path / "system.json"
    system_file.write_text(json.dumps({"noise_rad2": 0.5, "n_lgs": 4}))
    out = tmp_path / "db.npz"
    code, stdout, err = run_cli(["build", str(profile_csv), "--out", str(out), "--asterisms",
                                 "0.5", "2", "--system", str(system_file), "--chunk-size", "7",
                                 "--no-comparisons"], capsys)
    assert code == 0, err
    assert stdout == ""
    assert f"wrote {out}: 30 profiles x 2 asterisms" in err
    assert "read " in err and "kept 30" in err  # the import is accounted for
    db = load_database(out)
    assert db.system == SystemConfig(noise_rad2=0.5, n_lgs=4)
    profiles, _ = read_profiles(profile_csv)
    ref = build_database(profiles, SystemConfig(noise_rad2=0.5, n_lgs=4), (0.5, 2.0),
                         comparisons=False)
    # same numbers to rounding: BLAS in another process may sum the χ table in another order
    np.testing.assert_allclose(db.errors.total_nm, ref.errors.total_nm, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(db.profiles.cn2dh, profiles.cn2dh)
    assert db.info["build"]["inputs"]["profiles"] == str(profile_csv)
    assert not (tmp_path / "db.npz.partial").exists()  # resume directory removed once written


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory, profile_csv: Path) -> Path:
    out = tmp_path_factory.mktemp("built") / "db.npz"
    assert main(["build", str(profile_csv), "--out", str(out), "--asterisms", "1", "0.5", "4",
                 "--chunk-size", "16", "--quiet"]) == 0
    return out


def test_export_table_columns_and_values(built: Path, capsys) -> None:
    code, out, err = run_cli(["export", "table", "--db", str(built)], capsys)
    assert code == 0, err
    rows = list(csv.reader(io.StringIO(out)))
    labels = ["1", "0.5", "4"]
    assert rows[0] == TABLE_COLUMNS + [f"{kind}_{a}" for kind in (
        "tomo_nm", "total_nm", "tomography_nm", "noise_nm") for a in labels]
    db = load_database(built)
    assert len(rows) == 1 + len(db)
    frame = pd.read_csv(io.StringIO(out), dtype={"id": str, "time": str, "night": str},
                        keep_default_na=False)
    assert frame["id"].tolist() == db.profiles.ids.tolist()
    for c in ("r0_m", "theta0_arcsec", "heff_m", "gl_fraction"):
        np.testing.assert_array_equal(frame[c].to_numpy(), db.parameters[c].to_numpy())
    # exact decimal round trip of the errors, column by asterism
    np.testing.assert_array_equal(frame["tomo_nm_0.5"].to_numpy(), db.errors.total_nm[:, 1])
    np.testing.assert_array_equal(frame["tomo_nm_4"].to_numpy(), db.errors.total_nm[:, 2])
    # the physics the table must show: wider asterism, larger error
    assert (frame["tomo_nm_4"] > frame["tomo_nm_1"]).all()
    assert (frame["tomo_nm_1"] > frame["tomo_nm_0.5"]).all()
    # the parts under the JSON answers' names; the total is tomo_nm, in quadrature
    for i, a in enumerate(labels):
        np.testing.assert_array_equal(frame[f"total_nm_{a}"], frame[f"tomo_nm_{a}"])
        np.testing.assert_array_equal(frame[f"tomography_nm_{a}"], db.errors.tomography_nm[:, i])
        np.testing.assert_allclose(np.hypot(frame[f"tomography_nm_{a}"], frame[f"noise_nm_{a}"]),
                                   frame[f"total_nm_{a}"], rtol=1e-12)


def test_export_profiles_is_a_build_input(built: Path, tmp_path: Path, capsys) -> None:
    code, out, err = run_cli(["export", "profiles", "--db", str(built)], capsys)
    assert code == 0, err
    header = out.splitlines()[0].split(",")
    db = load_database(built)
    assert header == ["id"] + [str(int(h)) for h in db.profiles.heights_m]
    assert header[1:4] == ["0", "250", "500"] and header[-1] == "24750"
    exported = tmp_path / "exported.csv"
    exported.write_text(out)
    again, _ = read_profiles(exported)
    np.testing.assert_array_equal(again.cn2dh, db.profiles.cn2dh)
    np.testing.assert_array_equal(again.ids, db.profiles.ids)
    out2 = tmp_path / "again.npz"
    code, _, err = run_cli(["build", str(exported), "--out", str(out2), "--asterisms", "1",
                            "0.5", "4", "--quiet"], capsys)
    assert code == 0, err
    # equal to rounding: the χ tables come from BLAS products over other chunks of rows
    np.testing.assert_allclose(load_database(out2).errors.total_nm, db.errors.total_nm,
                               rtol=1e-12, atol=0)


def test_build_from_a_database_reuses_its_profiles(built: Path, tmp_path: Path, capsys,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    import zipfile

    from tomoscope.database import store

    out = tmp_path / "other-system.npz"
    code, _, err = run_cli(["build", str(built), "--out", str(out), "--asterisms", "2",
                            "--no-comparisons", "--quiet", "--layout", "stored"], capsys)
    assert code == 0, err
    a, b = load_database(built), load_database(out)
    np.testing.assert_array_equal(a.profiles.cn2dh, b.profiles.cn2dh)
    assert b.asterisms_arcmin.tolist() == [2.0]
    with zipfile.ZipFile(out) as z:
        assert {i.compress_type for i in z.infolist()} == {zipfile.ZIP_STORED}
    # a stored database, mapped, is a build input too: the same numbers again
    monkeypatch.setattr(store, "_MAP_MIN_MEMBER_BYTES", 1)
    monkeypatch.setattr(store, "MMAP_MIN_BYTES", 1)
    again = tmp_path / "again.npz"
    code, _, err = run_cli(["build", str(out), "--out", str(again), "--asterisms", "2",
                            "--no-comparisons", "--quiet"], capsys)
    assert code == 0, err
    assert "profiles.cn2dh" in load_database(out).info["mapped"]  # as the build opened it
    np.testing.assert_array_equal(load_database(again).errors.total_nm, b.errors.total_nm)


def test_export_without_db_uses_the_default(small_db_path: Path, tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    shutil.copy(small_db_path, tmp_path / "default.npz")
    monkeypatch.setenv("TOMOSCOPE_DATA_DIR", str(tmp_path))
    code, out, err = run_cli(["export", "table"], capsys)
    assert code == 0, err
    header = out.splitlines()[0].split(",")
    assert [c for c in header if c.startswith("tomo_nm_")] == ["tomo_nm_1", "tomo_nm_2",
                                                               "tomo_nm_4"]
    assert len(out.splitlines()) == 1 + len(load_database(small_db_path))


def test_labels() -> None:
    assert [asterism_label(a) for a in (1.0, 2.0, 4.0, 0.5, 0.25, 1.5)] == [
        "1", "2", "4", "0.5", "0.25", "1.5"]
    assert [altitude_label(h) for h in (0.0, 250.0, 24750.0, 125.5, 1e6)] == [
        "0", "250", "24750", "125.5", "1000000"]


@pytest.mark.parametrize(("args", "message"), [
    (["export", "table", "--db", "{tmp}/missing.npz"], "{tmp}/missing.npz: no such database"),
    (["export", "profiles", "--db", "{tmp}/foreign.npz"], "{tmp}/foreign.npz: not a tomoscope"),
    (["build", "{tmp}/none.csv", "--out", "{tmp}/x.npz"], "PROFILES: no such file"),
    (["build", "{csv}", "--out", "{tmp}/nodir/x.npz"], "--out: directory"),
    (["build", "{csv}", "--out", "{tmp}/x.npz", "--asterisms", "30"],
     "--asterisms: asterism_diameter_arcmin"),
    (["build", "{csv}", "--out", "{tmp}/x.npz", "--system", "{tmp}/bad.json"],
     "--system: {tmp}/bad.json: dm_pich_m: unknown system parameter"),
    (["build", "{csv}", "--out", "{tmp}/x.npz", "--system", "{tmp}/neg.json"],
     "--system: {tmp}/neg.json: noise_rad2: must be >= 0"),
    (["build", "{csv}", "--out", "{tmp}/x.npz", "--system", "{tmp}/foreign.npz"],
     "not valid JSON"),
    (["build", "{csv}", "--out", "{tmp}/x.npz", "--workers", "0"], "--workers: must be >= 1"),
    (["build", "{tmp}/broken.csv", "--out", "{tmp}/x.npz"], "broken.csv"),
])
def test_bad_input_exits_2_with_one_line(args, message, tmp_path: Path, profile_csv: Path,
                                         capsys) -> None:
    (tmp_path / "foreign.npz").write_text("not a database")
    (tmp_path / "bad.json").write_text(json.dumps({"dm_pich_m": 0.5}))
    (tmp_path / "neg.json").write_text(json.dumps({"noise_rad2": -1}))
    (tmp_path / "broken.csv").write_text("id,0,250\na,1e-13,oops\n")
    subst = {"tmp": str(tmp_path), "csv": str(profile_csv)}
    code, out, err = run_cli([a.format(**subst) for a in args], capsys)
    assert code == 2
    assert out == ""
    assert message.format(**subst) in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "x.npz").exists()


def test_build_on_a_dask_scheduler(dask_scheduler: str, built: Path, profile_csv: Path,
                                   tmp_path: Path, capsys) -> None:
    out = tmp_path / "dask.npz"
    code, _, err = run_cli(["build", str(profile_csv), "--out", str(out), "--asterisms", "1",
                            "0.5", "4", "--chunk-size", "16", "--scheduler", dask_scheduler],
                           capsys)
    assert code == 0, err
    assert f"dask({dask_scheduler})" in err
    np.testing.assert_array_equal(load_database(out).errors.total_nm,
                                  load_database(built).errors.total_nm)


def test_sigkilled_build_resumes_to_the_same_numbers(tmp_path: Path, make_small_profiles,
                                                     capsys) -> None:
    src = tmp_path / "profiles.csv"
    write_profiles(make_small_profiles(60, 2, seed=9), src, "csv-wide")
    out = tmp_path / "db.npz"
    partial = tmp_path / "db.npz.partial"
    cmd = [sys.executable, "-m", "tomoscope.cli.main", "build", str(src), "--out", str(out),
           "--asterisms", "1", "4", "--chunk-size", "5", "--no-comparisons"]
    # slow each chunk down so the kill lands mid-build whatever the engine's speed
    env = {**os.environ, "TOMOSCOPE_BUILD_THROTTLE_S": "0.5"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 240
        while len(list(partial.glob("chunk-*.npz"))) < 3:
            assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
            assert time.monotonic() < deadline, "no chunks written"
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert not out.exists()
    finished = len(list(partial.glob("chunk-*.npz")))
    assert 3 <= finished < 12

    rerun = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert rerun.returncode == 0, rerun.stderr
    assert f"resuming: {finished} of 12 chunks" in rerun.stderr, rerun.stderr
    assert not partial.exists()
    resumed = load_database(out)
    assert resumed.info["build"]["n_chunks_resumed"] == finished

    straight = tmp_path / "straight.npz"
    code, _, err = run_cli(cmd[3:5] + ["--out", str(straight)] + cmd[7:], capsys)
    assert code == 0, err
    ref = load_database(straight)
    for k in ("total_nm", "tomography_nm", "noise_nm", "rel_error_estimate"):
        np.testing.assert_array_equal(getattr(resumed.errors, k), getattr(ref.errors, k))
    np.testing.assert_array_equal(resumed.profiles.cn2dh, ref.profiles.cn2dh)


def test_saved_small_db_round_trips(small_db, tmp_path: Path) -> None:
    # what the fixture database stores survives another save/load unchanged
    path = save_database(small_db, tmp_path / "again.npz")
    again = load_database(path)
    np.testing.assert_array_equal(again.errors.total_nm, small_db.errors.total_nm)
    assert [c.name for c in again.comparisons] == [c.name for c in small_db.comparisons]
