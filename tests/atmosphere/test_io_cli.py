"""``tomoscope import`` and ``POST /uploads`` on the new formats and on hostile files: one error
line and exit 2 (a 422 naming the file field), never a traceback or a warning first."""

from __future__ import annotations

import gzip
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
from astropy.io import fits
from fastapi.testclient import TestClient

from tomoscope.atmosphere.formats import read_profiles

DATA = Path(__file__).resolve().parents[1] / "data"
ESO_FILE = DATA / "cn2_eso_258292_2.fits"
API = "/api/v1"


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "tomoscope.cli.main", *args],
                          capture_output=True, text=True, timeout=300)


def main_run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """The command in this process (a subprocess costs seconds of imports each)."""
    from tomoscope.cli.main import main

    rc = main(list(args))
    out, err = capsys.readouterr()
    return rc, out, err


def one_error_line(rc: int, err: str) -> str:
    assert rc == 2, (rc, err)
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("tomoscope import: error: "), err
    assert "Traceback" not in err and "Warning" not in err
    return lines[0]


def garbage_fits(tmp_path: Path) -> list[Path]:
    """FITS files broken in the ways that made astropy warn or raise."""
    good = tmp_path / "good.fits"
    fits.PrimaryHDU(np.vstack([np.arange(1.0, 36.0) * 1000, np.full(35, 7.0)])).writeto(good)
    raw = bytearray(good.read_bytes())
    out = []
    p = tmp_path / "truncated.fits"
    p.write_bytes(bytes(raw[:3000]))
    out.append(p)
    i = raw.index(b"END     ")
    bad = bytearray(raw)
    bad[i:i + 160] = b"BADVAL  = 1.0.0 / not a number".ljust(80) + b"END".ljust(80)
    p = tmp_path / "badcard.fits"
    p.write_bytes(bytes(bad))
    out.append(p)
    p = tmp_path / "noise.fits"
    p.write_bytes(b"SIMPLE  =                    T" + bytes(range(256)) * 40)
    out.append(p)
    p = tmp_path / "nonascii.fits"
    p.write_bytes(bytes(raw).replace(b"EXTEND  =", b"EXT\xe9ND  ="))
    out.append(p)
    # a table cut short (astropy warned "File may have been truncated", then the reader
    # failed on a reshape) and a table with an unparsable card (astropy's VerifyError)
    table = fits.BinTableHDU.from_columns(
        [fits.Column(name="CN2DH", format="10D", array=np.full((50, 10), 1e-14))])
    table.header["HSTART"] = 0.0
    table.header["HSTEP"] = 250.0
    tab = tmp_path / "table.fits"
    fits.HDUList([fits.PrimaryHDU(), table]).writeto(tab)
    whole = tab.read_bytes()
    p = tmp_path / "table_cut.fits"
    p.write_bytes(whole[:len(whole) - 3880])
    out.append(p)
    i = whole.index(b"HSTART  =")
    p = tmp_path / "table_card.fits"
    p.write_bytes(whole[:i] + b"HSTART  = 0.0.0".ljust(80) + whole[i + 80:])
    out.append(p)
    return out


def test_import_garbage_fits_prints_one_line(tmp_path: Path) -> None:
    # A real process with Python's default warning filters, so that a warning would be printed;
    # one process for all the files (imports take seconds).
    files = garbage_fits(tmp_path)
    script = ("import sys, warnings\nwarnings.simplefilter('default')\n"
              "from tomoscope.cli.main import main\n"
              "for f in sys.argv[1:]:\n"
              "    print('rc', main(['import', f]), file=sys.stderr, flush=True)\n")
    r = subprocess.run([sys.executable, "-c", script, *map(str, files)], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0 and r.stdout == "", (r.stdout, r.stderr)
    lines = r.stderr.splitlines()
    assert len(lines) == 2 * len(files), r.stderr
    for k, path in enumerate(files):
        line, rc = lines[2 * k], lines[2 * k + 1]
        assert rc == "rc 2", r.stderr
        assert line.startswith(f"tomoscope import: error: {path}"), r.stderr
    assert "Warning" not in r.stderr and "Traceback" not in r.stderr


def test_import_out_into_a_missing_folder_is_an_error(tmp_path: Path) -> None:
    missing = tmp_path / "nonexistent" / "dir"
    r = run("import", str(ESO_FILE), "--out", str(missing / "x.fits"))
    line = one_error_line(r.returncode, r.stderr)
    assert "does not exist" in line and str(missing) in line
    assert not (tmp_path / "nonexistent").exists()


def test_import_the_eso_file_reports_and_converts(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "eso.csv"
    rc, stdout, err = main_run(capsys, "import", str(ESO_FILE), "--out", str(out))
    assert rc == 0, err
    assert "profiles read: 5, kept: 5" in stdout
    assert "guessed: values: fractions in percent" in stdout
    assert "read: r0 (m, 500 nm, zenith): header keywords R0MEDIAN" in stdout
    a, _ = read_profiles(ESO_FILE)
    b, _ = read_profiles(out)
    np.testing.assert_array_equal(a.cn2dh, b.cn2dh)
    assert b.ids.tolist() == ["MEDIAN", "Q1", "Q2", "Q3", "Q4"]


def test_import_image_options(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, stdout, err = main_run(capsys, "import", str(ESO_FILE), "--r0", "0.1",
                               "--values", "percent")
    assert rc == 0, err
    assert "read: r0: given" in stdout and "read: values: percent (given)" in stdout
    for bad in (["--r0", "fast"], ["--r0", "0.1,0.2"], ["--r0", "-1"], ["--altitude-row", "11"],
                ["--altitude-row", "-1"], ["--altitude-unit", "km"]):
        one_error_line(*main_run(capsys, "import", str(ESO_FILE), *bad)[::2])
    csv = tmp_path / "p.csv"
    csv.write_text("id,0,250\nA,1e-13,1e-14\n")
    line = one_error_line(*main_run(capsys, "import", str(csv), "--values", "cn2dh")[::2])
    assert "FITS images only" in line


def test_import_hostile_headers_is_one_line(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    trillion = tmp_path / "trillion.fits"
    trillion.write_bytes(_header(SIMPLE=True, BITPIX=-64, NAXIS=2, NAXIS1=35,
                                 NAXIS2=999999999999) + b"\0" * 2880)
    line = one_error_line(*main_run(capsys, "import", str(trillion))[::2])
    assert "HDU 0, keyword NAXIS2: declares" in line
    bomb = tmp_path / "bomb.fits.gz"
    bomb.write_bytes(_bomb(_header(SIMPLE=True, BITPIX=8, NAXIS=2, NAXIS1=2**17,
                                   NAXIS2=2**16), 8 * 2**30))
    line = one_error_line(*main_run(capsys, "import", str(bomb), "--out",
                                    str(tmp_path / "x.csv"))[::2])
    assert "HDU 0" in line and "may hold" in line
    assert not (tmp_path / "x.csv").exists()


def test_build_reads_an_ini_folder(tmp_path: Path) -> None:
    from tomoscope.atmosphere.export_sim import format_p3_ini
    from tomoscope.database.store import load_database

    d = tmp_path / "ini"
    d.mkdir()
    h = np.array([30.0, 500.0, 4000.0, 12000.0])
    for name, j in (("a", [2e-13, 5e-14, 3e-14, 1e-14]), ("b", [1e-13, 1e-13, 5e-14, 2e-14])):
        (d / f"{name}.ini").write_text(format_p3_ini(heights_m=h, cn2dh=np.array(j)))
    out = tmp_path / "db.npz"
    r = run("build", str(d), "--out", str(out), "--asterisms", "1", "--no-comparisons",
            "--quiet")
    assert r.returncode == 0, r.stderr
    db = load_database(out)
    assert db.profiles.ids.tolist() == ["a", "b"]
    np.testing.assert_allclose(db.profiles.cn2dh[0], [2e-13, 5e-14, 3e-14, 1e-14], rtol=1e-12)
    assert db.info["build"]["inputs"]["import_report"]["format"] == "tiptop-ini"


# --- uploads ----------------------------------------------------------------------------------


@pytest.fixture
def client(small_db_path: Path, tmp_path: Path):  # type: ignore[no-untyped-def]
    from tomoscope.api.app import create_app
    from tomoscope.api.settings import Settings

    settings = Settings(db_path=small_db_path, state_dir=tmp_path / "state")
    with TestClient(create_app(settings)) as c:
        yield c


def _bomb(header: bytes, expanded: int) -> bytes:
    chunk = 64 * 2**20
    co = zlib.compressobj(9, zlib.DEFLATED, 31)
    member = co.compress(b"\0" * chunk) + co.flush()
    return gzip.compress(header) + member * (expanded // chunk)


def _header(**cards: object) -> bytes:
    hdr = fits.Header()
    for k, v in cards.items():
        hdr[k] = v
    return hdr.tostring().encode()


def test_hostile_fits_uploads_are_422(client: TestClient) -> None:
    trillion = _header(SIMPLE=True, BITPIX=-64, NAXIS=2, NAXIS1=35, NAXIS2=999999999999)
    bomb = _bomb(_header(SIMPLE=True, BITPIX=8, NAXIS=2, NAXIS1=2**17, NAXIS2=2**16),
                 8 * 2**30)
    assert len(bomb) < 9 * 2**20
    for name, body, keyword in (("t.fits", trillion + b"\0" * 2880, "NAXIS2"),
                                ("b.fits.gz", bomb, "NAXIS1")):
        r = client.post(f"{API}/uploads", files={"file": (name, body)})
        assert r.status_code == 422, r.text
        d = r.json()["detail"][0]
        assert d["loc"] == ["body", "file"] and d["column"] == keyword
        assert "HDU 0" in d["msg"] and "may hold" in d["msg"]
        assert "/" not in d["msg"].split(":")[0]  # the server's path is not shown


def test_eso_image_and_ini_uploads(client: TestClient, tmp_path: Path) -> None:
    r = client.post(f"{API}/uploads", files={"file": ("e.fits", ESO_FILE.read_bytes())})
    assert r.status_code == 201, r.text
    up = r.json()
    assert up["n_profiles"] == 5 and up["n_layers"] == 35
    assert up["report"]["format"] == "fits-image"
    assert any("percent" in g for g in up["report"]["guessed"])
    ini = (b"[atmosphere]\nSeeing = 0.7\nCn2Heights = [0, 1000, 10000]\n"
           b"Cn2Weights = [0.6, 0.3, 0.1]\n")
    r = client.post(f"{API}/uploads", files={"file": ("p.ini", ini)})
    assert r.status_code == 201, r.text
    assert r.json()["report"]["format"] == "tiptop-ini"


def test_hostile_fits_uploads_against_a_real_server(small_db_path: Path, tmp_path: Path) -> None:
    """The same through uvicorn as ``tomoscope serve`` runs it: 422s, and the server serves on."""
    import socket
    import threading
    import time

    import httpx
    import uvicorn

    from tomoscope.api.app import create_app, server_config
    from tomoscope.api.settings import Settings

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = int(sock.getsockname()[1])
    settings = Settings(db_path=small_db_path, state_dir=tmp_path / "state", host="127.0.0.1",
                        port=port)
    server = uvicorn.Server(server_config(create_app(settings), settings, "warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + 60
        while not server.started:
            assert thread.is_alive() and time.monotonic() < deadline, "uvicorn did not start"
            time.sleep(0.05)
        trillion = _header(SIMPLE=True, BITPIX=-64, NAXIS=2, NAXIS1=35, NAXIS2=999999999999)
        bomb = _bomb(_header(SIMPLE=True, BITPIX=8, NAXIS=2, NAXIS1=2**17, NAXIS2=2**16),
                     8 * 2**30)
        small = fits.HDUList([fits.PrimaryHDU(np.vstack([np.arange(1.0, 36.0), np.ones(35)]))])
        buf = tmp_path / "s.fits"
        small.writeto(buf)
        trailing = _bomb(buf.read_bytes(), 8 * 2**30)  # a good image, then 8 GiB of zeros
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=120) as c:
            for name, body in (("t.fits", trillion + b"\0" * 2880), ("b.fits.gz", bomb)):
                r = c.post(f"{API}/uploads", files={"file": (name, body)})
                assert r.status_code == 422, r.text
                assert "HDU 0" in r.json()["detail"][0]["msg"]
            r = c.post(f"{API}/uploads", files={"file": ("g.fits.gz", trailing)})
            # altitudes 1..35 (km, guessed), one row of 1s: neither Cn2dh, percent nor fractions
            assert r.status_code == 422, r.text
            assert "neither Cn2dh" in r.json()["detail"][0]["msg"]
            assert c.get(f"{API}/health").status_code == 200
    finally:
        server.should_exit = True
        thread.join(timeout=10)
