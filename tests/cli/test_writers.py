"""Writers on the command line: a full disk, a read-only mount or a missing folder is one line
and exit status 2, never a traceback."""

from __future__ import annotations

import errno
import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tomoscope.atmosphere.formats import write_profiles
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

    def read_only(db, path, **options):  # type: ignore[no-untyped-def]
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


# -- inputs bounded while read; --out never loses what the user has ------------------------------
@pytest.fixture(scope="module")
def hostile_inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A 1-profile CSV of 10⁶ altitude columns and 2 GB sparse files (no data on disk); the
    modules the commands import are imported here, so that the timings are of the refusals."""
    import tomoscope.atmosphere.formats  # noqa: F401
    import tomoscope.cli.build  # noqa: F401
    import tomoscope.cli.generate  # noqa: F401
    import tomoscope.service.tomography  # noqa: F401

    d = tmp_path_factory.mktemp("hostile-inputs")
    wide = d / "wide.csv"
    n = 10**6
    wide.write_text("id," + ",".join(str(10 * i) for i in range(n)) + "\np1,"
                    + ",".join(["1e-16"] * n) + "\n")
    files = {"wide": wide}
    for name in ("sparse.csv", "sparse.json"):
        with open(d / name, "wb") as fh:
            fh.truncate(2 * 2**30)
        files[name.replace(".", "_")] = d / name
    return files


WIDE_REFUSAL = ("{wide}, row 1: 1000001 columns, more than the 10004 a header may have (id, "
                "time, night, source and at most 10000 altitude bins)")


@pytest.mark.parametrize("args, message", [
    # tomo sorts a request from a profile file by the file's first bytes: neither opens as JSON
    # does, so the profile readers refuse them, from the first chunk or the size
    (["tomo", "/dev/zero"], "/dev/zero, row 1: contains a NUL byte: not a text file"),
    (["tomo", "{sparse_json}"], "{sparse_json}: 2147483648 bytes: larger than the"),
    (["import", "/dev/zero"], "/dev/zero, row 1: contains a NUL byte: not a text file"),
    (["build", "{csv}", "--out", "{tmp}/db.npz", "--system", "/dev/zero"],
     "--system: /dev/zero: not valid JSON (it begins with byte b'\\x00'"),
    (["import", "{sparse_csv}"], "{sparse_csv}: 2147483648 bytes: larger than the 268435456"),
    (["build", "{sparse_csv}", "--out", "{tmp}/db.npz"],
     "{sparse_csv}: 2147483648 bytes: larger than the 268435456"),
    (["import", "{wide}"],
     WIDE_REFUSAL),
    (["build", "{wide}", "--out", "{tmp}/db.npz"],
     WIDE_REFUSAL),
])
def test_hostile_inputs_are_refused_at_once(args: list[str], message: str, profile_csv: Path,
                                            hostile_inputs: dict[str, Path], tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    names = {k: str(v) for k, v in hostile_inputs.items()}
    argv = [a.format(csv=profile_csv, tmp=tmp_path, **names) for a in args]
    t0 = time.monotonic()
    code = main(argv)
    elapsed = time.monotonic() - t0
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    assert err.startswith(f"tomoscope {args[0]}: error: "
                          + message.format(tmp=tmp_path, **names)), err
    assert elapsed < 1.0, f"{argv}: refused after {elapsed:.2f} s"
    assert not (tmp_path / "db.npz").exists()


def _state(path: Path) -> tuple[bytes, int, int]:
    st = path.stat()
    return path.read_bytes(), st.st_ino, st.st_mtime_ns


def test_out_that_is_the_input_is_refused(profile_csv: Path, tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / "withnan.csv"
    lines = profile_csv.read_text().splitlines()
    lines[1] = lines[1].rsplit(",", 1)[0] + ",nan"  # a NaN bin: the import would change it
    src.write_text("\n".join(lines) + "\n")
    link = tmp_path / "link.csv"
    os.link(src, link)
    before = _state(src)
    for argv in (["build", str(src), "--out", str(src), "--quiet"],
                 ["build", str(src), "--out", str(link), "--quiet"],
                 ["import", str(src), "--out", str(src)],
                 ["import", str(src), "--out", str(tmp_path / "." / "withnan.csv")],
                 ["import", str(link), "--out", str(src)]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()[-1]
        assert "--out: " in err and "is the input" in err, err
    assert _state(src) == before


def test_out_that_is_not_a_regular_file_is_left_alone(profile_csv: Path, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    import stat

    nodes = [tmp_path / "fifo"]
    os.mkfifo(nodes[0])
    if os.geteuid() == 0:  # a device node of our own, as /dev/null is (never /dev/null itself)
        os.mknod(tmp_path / "null", 0o666 | stat.S_IFCHR, os.makedev(1, 3))
        nodes.append(tmp_path / "null")
    for node in nodes:
        kind = stat.S_IFMT(os.lstat(node).st_mode)
        for argv in (["build", str(profile_csv), "--out", str(node), "--quiet"],
                     ["import", str(profile_csv), "--out", str(node)]):
            assert main(argv) == 2, argv
            err = capsys.readouterr().err.strip().splitlines()[-1]
            assert err.endswith(f"--out: {node} is not a regular file (a device, a FIFO or a "
                                "socket): it is not replaced"), err
        assert stat.S_IFMT(os.lstat(node).st_mode) == kind


@pytest.mark.parametrize("umask", [0o022, 0o027, 0o002])
def test_written_files_take_the_umask_and_keep_a_replaced_mode(umask: int, tmp_path: Path
                                                               ) -> None:
    from tomoscope.atomic import NotARegularFile, atomic_write

    old = os.umask(umask)
    try:
        new = tmp_path / "new.bin"
        with atomic_write(new) as fh:
            fh.write(b"x")
        assert new.stat().st_mode & 0o777 == 0o666 & ~umask
        private = tmp_path / "private.bin"
        private.write_bytes(b"old")
        private.chmod(0o600)
        link = tmp_path / "link.bin"
        link.symlink_to(private)
        with atomic_write(link) as fh:  # through the link: the link stays
            fh.write(b"new")
        assert link.is_symlink() and private.read_bytes() == b"new"
        assert private.stat().st_mode & 0o777 == 0o600
        with pytest.raises(NotARegularFile), atomic_write(tmp_path) as fh:
            fh.write(b"never")
    finally:
        os.umask(old)
