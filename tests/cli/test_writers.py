"""Writers on the command line: a full disk, a read-only mount or a missing folder is one line
and exit status 2, never a traceback."""

from __future__ import annotations

import errno
import json
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tomoscope.atmosphere.io import write_profiles
from tomoscope.cli.main import main


@pytest.fixture(scope="module")
def profile_csv(tmp_path_factory: pytest.TempPathFactory, make_small_profiles) -> Path:
    path = tmp_path_factory.mktemp("writers") / "profiles.csv"
    write_profiles(make_small_profiles(30, 2, seed=5), path, "csv-wide")
    return path


def _small_files_only() -> None:  # pragma: no cover - runs in the child
    # A file-size limit makes every write past 8 kB fail with EFBIG, as a full disk fails
    # with ENOSPC: the same OSError path through the real code.
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (8 * 1024, 8 * 1024))


def test_build_on_a_full_disk_is_one_line(profile_csv: Path, tmp_path: Path) -> None:
    out = tmp_path / "db.npz"
    run = subprocess.run(
        [sys.executable, "-m", "tomoscope.cli.main", "build", str(profile_csv), "--out",
         str(out), "--asterisms", "1", "--no-comparisons", "--quiet"],
        capture_output=True, text=True, timeout=600, preexec_fn=_small_files_only)
    assert run.returncode == 2, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in run.stderr, run.stderr
    assert lines[0].startswith("tomoscope build: error: ") and "too large" in lines[0].lower()
    assert not out.exists()


def test_build_on_a_read_only_mount_is_one_line(profile_csv: Path, tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    from tomoscope.cli import build

    def read_only(db, path):  # type: ignore[no-untyped-def]
        raise OSError(errno.EROFS, "Read-only file system", str(path))

    monkeypatch.setattr(build, "save_database", read_only)
    out = tmp_path / "db.npz"
    code = main(["build", str(profile_csv), "--out", str(out), "--asterisms", "1",
                 "--no-comparisons", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.strip() == (f"tomoscope build: error: --out: cannot write {out}: Read-only file "
                           f"system (the finished chunks are kept in {out}.partial)")


@pytest.mark.parametrize("args", [
    ["build", "{csv}", "--out", "{tmp}/missing/db.npz"],
    ["build", "{csv}", "--out", "{tmp}/db.npz", "--system", "{tmp}/missing/system.json"],
    ["tomo", "{tmp}/missing/request.json"],
])
def test_missing_folders_are_one_line(args: list[str], profile_csv: Path, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    argv = [a.format(csv=profile_csv, tmp=tmp_path) for a in args]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "missing" in err, err


def test_an_oserror_anywhere_in_a_command_is_one_line(tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch,
                                                      capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    from tomoscope.service import tomography

    def full(*args, **kwargs):  # type: ignore[no-untyped-def]
        raise OSError(errno.ENOSPC, "No space left on device", "/var/tmp/x")

    monkeypatch.setattr(tomography, "evaluate", full)
    req = tmp_path / "r.json"
    req.write_text(json.dumps({"profile": {"heights_m": [0], "cn2dh": [1e-13]}}))
    assert main(["tomo", str(req)]) == 2
    assert capsys.readouterr().err.strip() == (
        "tomoscope tomo: error: No space left on device: /var/tmp/x")


@pytest.mark.parametrize("payload, field", [
    (b"[" * 100_000 + b"]" * 100_000, "request: JSON nested deeper than 64 levels"),
    (b'{"profile": {"heights_m": [0, 1e309], "cn2dh": [1e-13, 1e-13]}}',
     "profile.heights_m[1]: must be finite"),
    ('{"profile": {"heights_m": [0], "cn2dh": [1e-13]}, "\u00e9": 1}'.encode("latin-1"),
     "request: not UTF-8 text (byte 0xe9 at offset"),
])
def test_tomo_hostile_files_are_one_line(payload: bytes, field: str, tmp_path: Path) -> None:
    req = tmp_path / "r.json"
    req.write_bytes(payload)
    run = subprocess.run([sys.executable, "-m", "tomoscope.cli.main", "tomo", str(req)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 2 and run.stdout == ""
    assert run.stderr.startswith(f"tomoscope tomo: error: {field}"), run.stderr
    assert len(run.stderr.strip().splitlines()) == 1
