"""``tomoscope table`` and ``tomoscope report`` on a database made by the real build."""

import json
import re

import numpy as np
import pytest

from tomoscope.api.report import ReportOptions, build_report, plotly_js
from tomoscope.cli.main import main
from tomoscope.database.store import load_database


def test_table_text_csv_json(built_db_path, capsys):
    db = load_database(built_db_path)
    assert main(["table", "--db", str(built_db_path), "--format", "json"]) == 0
    t = json.loads(capsys.readouterr().out)
    assert t["asterisms_arcmin"] == [1.0, 4.0]
    rows = {r["name"]: r for r in t["rows"]}
    np.testing.assert_allclose(rows["database"]["median_nm"],
                               np.median(db.errors.total_nm, axis=0))
    for c in db.comparisons:
        np.testing.assert_allclose(rows[c.name]["median_nm"], c.errors.total_nm.reshape(-1))
    assert {"eso35-median", "category-all", "cluster-01-medoid"} <= set(rows)
    assert main(["table", "--db", str(built_db_path), "--format", "csv"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("name,kind,n_profiles,q1_nm_1,median_nm_1")
    assert len(lines) == 1 + len(t["rows"])
    assert main(["table", "--db", str(built_db_path), "--kind", "noise"]) == 0
    text = capsys.readouterr().out
    assert "1' (noise, nm)" in text and "eso35-q4" in text


def test_table_bad_database_exits_2(tmp_path, capsys):
    bad = tmp_path / "x.npz"
    bad.write_text("not a database")
    assert main(["table", "--db", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("tomoscope table: error:") and "x.npz" in err and err.count("\n") == 1


def test_report_is_self_contained(built_db_path, tmp_path, capsys):
    out = tmp_path / "r.html"
    assert main(["report", "--db", str(built_db_path), "--out", str(out), "--no-engine"]) == 0
    html = out.read_text("utf-8")
    assert plotly_js()[:2000] in html  # plotly.js inlined
    assert not re.search(r"<script[^>]+src=", html)  # nothing fetched from a network
    assert html.count('class="fig"') >= 4  # figures drawn in the page by the dashboard's builders
    assert 'id="tomoscope-modules"' in html and "export function histogramFigure" in html
    for title in ("Comparison table", "Distribution of the tomographic error",
                  "Percentile at 1′ against 4′", "Error against integrated parameters",
                  "Representative profiles", "Pairs with r0"):
        assert title in html
    assert main(["report", "--db", str(built_db_path), "--out",
                 str(tmp_path / "missing" / "r.html")]) == 2


@pytest.mark.slow
def test_report_with_engine_analyses(built_db_path):
    db = load_database(built_db_path)
    html = build_report(db, ReportOptions(compression_sample=3, compression_layers=(1, 5)))
    for title in ("Scaling with asterism diameter", "Averaging study",
                  "Equivalent-layer compression"):
        assert title in html
