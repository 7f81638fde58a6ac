"""``tomoscope select``: the API's choice of representative profiles, with percentile tracks."""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from tomoscope.api.app import create_app
from tomoscope.api.settings import Settings
from tomoscope.atmosphere.formats import read_profiles
from tomoscope.cli.main import main
from tomoscope.database.store import default_database_path, load_database

API = "/api/v1/databases/default/select"
_API_KEYS = ("asterisms_arcmin", "targets", "weights", "index", "ids", "distance",
             "percentiles", "values")


@pytest.fixture(scope="module")
def default_db() -> Any:
    return load_database(default_database_path())


@pytest.fixture(scope="module")
def api(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    """The app over the shipped default database, in process."""
    settings = Settings(db_path=default_database_path(),  # type: ignore[call-arg]
                        state_dir=tmp_path_factory.mktemp("state"))
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        yield c


def select(capsys: pytest.CaptureFixture[str], *args: str) -> dict[str, Any]:
    assert main(["select", *args]) == 0, capsys.readouterr().err
    out: dict[str, Any] = json.loads(capsys.readouterr().out)
    return out


def _rank_percentile(column: np.ndarray, row: int) -> float:
    """Percentile of one value within its column, counted directly (ties count half)."""
    v = column[row]
    return float(100.0 * (np.count_nonzero(column < v) + 0.5 * np.count_nonzero(column == v))
                 / column.size)


@pytest.mark.parametrize(("args", "body"), [
    ((), {}),
    (("--error-pct", "90", "--r0-pct", "20", "--theta0-pct", "75", "--weights",
      "error=2,theta0=0.5", "-n", "5", "--asterisms", "4,1"),
     {"error_pct": 90, "r0_pct": 20, "theta0_pct": 75, "weights": {"error": 2, "theta0": 0.5},
      "n": 5, "asterisms_arcmin": [4, 1]}),
    (("--joint", "--error-pct", "10", "-n", "4"), {"joint": True, "error_pct": 10, "n": 4}),
])
def test_select_equals_the_api_and_tracks_the_database_asterisms(
        args: tuple[str, ...], body: dict[str, Any], api: TestClient, default_db: Any,
        capsys: pytest.CaptureFixture[str]) -> None:
    r = api.post(API, json=body)
    assert r.status_code == 200, r.text
    expected = r.json()["selections"]
    doc = select(capsys, *args)
    assert doc["n_database"] == len(default_db)
    assert len(doc["selections"]) == len(expected)
    errors, built = default_db.errors.total_nm, list(default_db.errors.asterisms_arcmin)
    for got, want in zip(doc["selections"], expected, strict=True):
        assert {k: got[k] for k in _API_KEYS} == {k: want[k] for k in _API_KEYS}
        assert [t["id"] for t in got["tracks"]] == got["ids"]
        for rank, (row, track) in enumerate(zip(got["index"], got["tracks"], strict=True)):
            t = track["asterisms"]
            assert t["diameters_arcmin"] == built and track["diameters"] is None
            direct = [_rank_percentile(errors[:, k], row) for k in range(len(built))]
            assert np.allclose(t["percentile"], direct, rtol=0, atol=1e-9)
            assert t["low"] == min(t["percentile"]) and t["high"] == max(t["percentile"])
            if len(got["asterisms_arcmin"]) == 1:  # the chosen percentile is on the track
                k = built.index(got["asterisms_arcmin"][0])
                assert t["percentile"][k] == pytest.approx(got["percentiles"]["error"][rank])


def test_engine_track_at_a_built_diameter_is_the_database_percentile(
        default_db: Any, capsys: pytest.CaptureFixture[str]) -> None:
    # the engine run again on every profile at a diameter the database was built at
    doc = select(capsys, "-n", "3", "--asterisms", "2", "--track", "2")
    for track in doc["selections"][0]["tracks"]:
        engine, built = track["diameters"], track["asterisms"]
        assert engine["diameters_arcmin"] == [2.0]
        k = built["diameters_arcmin"].index(2.0)
        assert engine["percentile"][0] == pytest.approx(built["percentile"][k], abs=0.02)
        assert engine["error_nm"][0] == pytest.approx(built["error_nm"][k], rel=1e-9)
        assert engine["low"] == engine["high"] == engine["percentile"][0]


def test_csv_and_tiptop_outputs(default_db: Any, tmp_path: Path,
                                capsys: pytest.CaptureFixture[str]) -> None:
    doc = select(capsys, "-n", "2")
    out = tmp_path / "sel.csv"
    assert main(["select", "-n", "2", "--format", "csv", "--out", str(out)]) == 0
    rows = list(csv.DictReader(io.StringIO(out.read_text())))
    assert [r["id"] for r in rows] == [i for s in doc["selections"] for i in s["ids"]]
    first = doc["selections"][0]
    assert float(rows[0]["error_percentile"]) == first["percentiles"]["error"][0]
    assert float(rows[0]["track_asterisms_high"]) == first["tracks"][0]["asterisms"]["high"]
    folder = tmp_path / "ini"
    assert main(["select", "-n", "2", "--asterisms", "1", "--format", "ini", "--out",
                 str(folder)]) == 0
    files = sorted(folder.iterdir())
    assert len(files) == 2 and files[0].name.startswith("1-01-")
    back, _ = read_profiles(files[0])
    row = doc["selections"][0]["index"][0]
    j = default_db.profiles.cn2dh[row]
    keep = j > 0
    assert np.allclose(back.cn2dh[0], j[keep], rtol=1e-6)


@pytest.mark.parametrize(("args", "named"), [
    (("--error-pct", "101"), "--error-pct"),
    (("--asterisms", "3"), "--asterisms: asterism 3 arcmin not in this database"),
    (("--weights", "seeing=1"), "--weights"),
    (("--weights", "error=0,r0=0,theta0=0"), "--weights: at least one"),
    (("--track", "-1"), "--track"),
    (("-n", "0"), "--n"),
    (("--format", "ini"), "--out"),
    (("--db", "/nonexistent/x.npz"), "/nonexistent/x.npz"),
])
def test_bad_input_is_exit_2_naming_the_argument(
        args: tuple[str, ...], named: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["select", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("tomoscope select: error:") and named in err
