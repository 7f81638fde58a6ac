"""Read endpoints in process: databases, table, profiles, downloads, comparisons, analyses."""

from __future__ import annotations

import csv
import io
import math

import numpy as np
import pytest
from scipy import stats

from tomoscope import __version__
from tomoscope.atmosphere.reference import reference_profile
from tomoscope.fourier import ENGINE_VERSION

API = "/api/v1"
K500 = 2 * math.pi / 500e-9


def r0_closed_form(cn2dh: np.ndarray) -> np.ndarray:
    """Fried parameter r0 = (0.423 k² Σ J)^(-3/5) at 500 nm, zenith (docs/design.md#units)."""
    return (0.423 * K500**2 * cn2dh.sum(axis=-1)) ** (-0.6)


def test_health_reports_versions(session_client):
    r = session_client.get(f"{API}/health")
    assert r.status_code == 200
    body = r.json()
    assert body["status"] == "ok"
    assert body["version"] == __version__
    assert body["engine_version"] == ENGINE_VERSION
    assert body["plotly_bundle"] == "partial"  # the dashboard's trace types only
    assert body["plotly_url"] == f"/vendor/plotly-{body['plotly_version']}-tomoscope.min.js"


def test_database_list_describes_the_default(session_client, api_db):
    r = session_client.get(f"{API}/databases")
    assert r.status_code == 200
    (d,) = [d for d in r.json() if d["id"] == "default"]
    assert d["is_default"] and d["source"] == "default" and d["has_errors"]
    assert d["n_profiles"] == len(api_db)
    assert d["asterisms_arcmin"] == api_db.asterisms_arcmin.tolist()
    assert d["system"] == api_db.system.to_dict()
    assert session_client.get(f"{API}/databases/default/system").json() == api_db.system.to_dict()


def test_unknown_database_is_404(session_client):
    for path in ("table", "system", "profiles", "comparisons", "distribution"):
        r = session_client.get(f"{API}/databases/nosuchdb/{path}")
        assert r.status_code == 404, path
        assert "nosuchdb" in r.json()["detail"]


def test_table_columns_match_the_database(session_client, api_db):
    r = session_client.get(f"{API}/databases/default/table")
    assert r.status_code == 200
    t = r.json()
    assert t["ids"] == api_db.profiles.ids.tolist()
    np.testing.assert_allclose(t["r0_m"], r0_closed_form(api_db.profiles.cn2dh), rtol=1e-12)
    for j, a in enumerate(api_db.asterisms_arcmin):
        key = f"{a:g}"
        np.testing.assert_array_equal(t["total_nm"][key], api_db.errors.total_nm[:, j])
        np.testing.assert_array_equal(t["noise_nm"][key], api_db.errors.noise_nm[:, j])


def test_table_is_gzipped_and_revalidated(session_client):
    url = f"{API}/databases/default/table"
    r = session_client.get(url, headers={"Accept-Encoding": "gzip"})
    assert r.headers["content-encoding"] == "gzip"
    etag = r.headers["etag"]
    raw = session_client.get(url, headers={"Accept-Encoding": "identity"})
    assert "content-encoding" not in raw.headers
    assert raw.json() == r.json()
    again = session_client.get(url, headers={"If-None-Match": etag})
    assert again.status_code == 304 and again.content == b""


def test_profile_filters_select_exactly_the_matching_rows(session_client, api_db):
    r0 = r0_closed_form(api_db.profiles.cn2dh)
    lo, hi = np.quantile(r0, [0.25, 0.75])
    err2 = api_db.errors.total_nm[:, list(api_db.asterisms_arcmin).index(2.0)]
    emax = float(np.median(err2))
    r = session_client.get(
        f"{API}/databases/default/profiles",
        params={"r0_min": lo, "r0_max": hi, "error_max": emax, "asterism": 2, "limit": 1000},
    )
    assert r.status_code == 200
    want = api_db.profiles.ids[(r0 >= lo) & (r0 <= hi) & (err2 <= emax)].tolist()
    body = r.json()
    assert body["total"] == len(want)
    assert [it["id"] for it in body["items"]] == want


def test_profile_paging_and_night_filter(session_client, api_db):
    ids = api_db.profiles.ids.tolist()
    r = session_client.get(f"{API}/databases/default/profiles", params={"offset": 5, "limit": 7})
    body = r.json()
    assert body["total"] == len(ids)
    assert [it["id"] for it in body["items"]] == ids[5:12]
    night = str(api_db.profiles.meta["night"].iloc[-1])
    r = session_client.get(f"{API}/databases/default/profiles",
                           params={"night": night, "limit": 1000})
    want = api_db.profiles.ids[(api_db.profiles.meta["night"] == night).to_numpy()].tolist()
    assert [it["id"] for it in r.json()["items"]] == want


def test_time_filter(session_client, api_db):
    times = api_db.profiles.meta["time"].tolist()
    mid = sorted(times)[len(times) // 2]
    r = session_client.get(f"{API}/databases/default/profiles",
                           params={"time_from": mid, "limit": 1000})
    assert r.status_code == 200
    assert r.json()["total"] == sum(t >= mid for t in times)


def test_error_filter_needs_an_asterism(session_client):
    r = session_client.get(f"{API}/databases/default/profiles", params={"error_max": 100})
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["query", "asterism"]
    r = session_client.get(f"{API}/databases/default/profiles",
                           params={"error_max": 100, "asterism": 3.5})
    assert r.status_code == 422 and "3.5" in r.json()["detail"][0]["msg"]


def test_profile_detail_has_parameters_errors_and_percentiles(session_client, api_db):
    i = 7
    pid = api_db.profiles.ids[i]
    r = session_client.get(f"{API}/databases/default/profiles/{pid}")
    assert r.status_code == 200
    d = r.json()
    assert d["cn2dh"] == api_db.profiles.cn2dh[i].tolist()
    assert d["parameters"]["r0_m"] == pytest.approx(r0_closed_form(api_db.profiles.cn2dh[i]))
    for j, e in enumerate(d["errors"]):
        col = api_db.errors.total_nm[:, j]
        assert e["total_nm"] == col[i]
        assert e["percentile"] == pytest.approx(stats.percentileofscore(col, col[i], kind="mean"))
        assert e["total_nm"] ** 2 == pytest.approx(e["tomography_nm"] ** 2 + e["noise_nm"] ** 2,
                                                   rel=1e-9)


def test_unknown_profile_is_404(session_client):
    r = session_client.get(f"{API}/databases/default/profiles/not-a-profile")
    assert r.status_code == 404 and "not-a-profile" in r.json()["detail"]
    r = session_client.get(f"{API}/databases/default/profiles/not-a-profile/download")
    assert r.status_code == 404


def test_downloads_round_trip(session_client, api_db):
    i = 3
    pid = api_db.profiles.ids[i]
    h, j = api_db.profiles.heights_m, api_db.profiles.cn2dh[i]
    base = f"{API}/databases/default/profiles/{pid}/download"

    r = session_client.get(base, params={"format": "csv"})
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    assert f'filename="{pid}.csv"' in r.headers["content-disposition"]
    rows = list(csv.reader(io.StringIO(r.text)))
    assert rows[0][:3] == ["id", "time", "night"] and rows[1][0] == pid
    np.testing.assert_allclose([float(x) for x in rows[0][3:]], h)
    np.testing.assert_array_equal([float(x) for x in rows[1][3:]], j)

    from astropy.io import fits

    r = session_client.get(base, params={"format": "fits"})
    with fits.open(io.BytesIO(r.content)) as hdul:
        np.testing.assert_array_equal(hdul["PROFILE"].data["CN2DH"], j)
        np.testing.assert_array_equal(hdul["PROFILE"].data["HEIGHT"], h)
        assert hdul["PROFILE"].header["PROF_ID"] == pid

    r = session_client.get(base, params={"format": "ini"})
    import configparser

    cp = configparser.ConfigParser()
    cp.read_string(r.text)
    atm = cp["atmosphere"]
    weights = np.array(eval(atm["Cn2Weights"]))  # a Python list literal, as P3 reads it
    assert weights.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(weights, j / j.sum())
    # TipTop/P3's convention, r0 = 0.976 λ / seeing, so that it reads this profile's r0 back
    seeing = 0.976 * 500e-9 / r0_closed_form(j) * 180 * 3600 / math.pi
    assert float(atm["Seeing"]) == pytest.approx(seeing)

    r = session_client.get(base, params={"format": "json"})
    assert r.json()["id"] == pid
    assert session_client.get(base, params={"format": "xls"}).status_code == 422


def test_comparisons_include_the_eso35_profiles(session_client):
    r = session_client.get(f"{API}/databases/default/comparisons")
    assert r.status_code == 200
    by_name = {c["name"]: c for c in r.json()}
    assert "eso35-median" in by_name
    c = by_name["eso35-median"]
    ref = reference_profile("eso35-median")
    np.testing.assert_allclose(c["cn2dh"], ref.cn2dh)
    assert c["parameters"]["r0_m"] == pytest.approx(float(ref.r0_m))
    assert all(0 <= e["percentile"] <= 100 for e in c["errors"])


def test_median_profile_is_the_median_of_normalised_shapes(session_client, api_db):
    r = session_client.get(f"{API}/databases/default/median-profile")
    assert r.status_code == 200
    m = np.array(r.json()["cn2dh"])
    j = api_db.profiles.cn2dh
    # Its total is the median shape's total times the median total, below the median total.
    assert m.sum() <= np.median(j.sum(axis=1)) * (1 + 1e-12)
    # A bin's value lies between the smallest and largest normalised value times the median.
    norm = j / j.sum(axis=1, keepdims=True) * np.median(j.sum(axis=1))
    assert np.all(m >= norm.min(axis=0) - 1e-30) and np.all(m <= norm.max(axis=0) + 1e-30)
    assert [e["asterism_arcmin"] for e in r.json()["errors"]] == api_db.asterisms_arcmin.tolist()


def test_distribution_quartiles_match_numpy(session_client, api_db):
    r = session_client.get(f"{API}/databases/default/distribution", params={"asterism": 1})
    assert r.status_code == 200
    (d,) = r.json()["distributions"]
    col = api_db.errors.total_nm[:, 0]
    np.testing.assert_allclose(d["quartiles_nm"], np.percentile(col, [25, 50, 75]), rtol=1e-12)


def test_percentiles_and_select_and_density(session_client, api_db):
    r = session_client.get(f"{API}/databases/default/percentiles", params={"a": 1, "b": 4})
    assert r.status_code == 200
    rho = stats.spearmanr(api_db.errors.total_nm[:, 0], api_db.errors.total_nm[:, 2]).statistic
    assert r.json()["spearman_rho"] == pytest.approx(rho)
    r = session_client.post(f"{API}/databases/default/select",
                            json={"asterisms_arcmin": [2], "error_pct": 50, "n": 3})
    assert r.status_code == 200
    (sel,) = r.json()["selections"]
    assert len(sel["ids"]) == 3 and set(sel["ids"]) <= set(api_db.profiles.ids)
    r = session_client.get(f"{API}/databases/default/density", params={"asterism": 2})
    assert r.status_code == 200
    names = {c["name"] if "name" in c else c.get("parameter") for c in r.json()["correlations"]}
    assert "r0_m" in names


def test_bad_analysis_parameters_name_the_field(session_client):
    r = session_client.get(f"{API}/databases/default/percentiles", params={"a": 1, "b": 9})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["query", "b"]
    r = session_client.post(f"{API}/databases/default/select", json={"error_pct": 101})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "error_pct"]
    r = session_client.get(f"{API}/databases/default/distribution", params={"bins": 1})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["query", "bins"]


# -- a large database: aggregates of every profile, points decimated ------------------------------
@pytest.fixture(scope="module")
def large_client(api_db_path, tmp_path_factory):
    """The test database served as a large one (threshold and subset lowered by settings)."""
    from fastapi.testclient import TestClient
    from tests.api.conftest import make_settings

    from tomoscope.api.app import create_app

    s = make_settings(api_db_path, tmp_path_factory.mktemp("large-state"),
                      large_database_profiles=50, decimated_points=40)
    with TestClient(create_app(s), raise_server_exceptions=False) as c:
        yield c


def test_large_database_statistics_are_those_of_every_profile(large_client, api_db):
    r = large_client.get(f"{API}/databases/default/table?points=auto").json()
    n = len(api_db)
    # 40 stratified rows and the profile each bar selects
    assert r["decimated"] and r["n_profiles"] == n and 40 <= r["n_points"] < n
    assert {p for h in r["histograms"] for p in h["representative"] if p} <= set(r["ids"])
    rows = np.asarray(r["rows"])
    assert np.all(np.diff(rows) > 0)
    assert r["ids"] == api_db.profiles.ids[rows].tolist()
    ast = api_db.errors.asterisms_arcmin
    mid = api_db.errors.total_nm[:, (ast.size - 1) // 2]
    # stratified by the error at the middle asterism: both extremes are among the points
    assert {int(np.argmin(mid)), int(np.argmax(mid))} <= set(rows.tolist())
    for i, a in enumerate(ast):
        col = api_db.errors.total_nm[:, i]
        h = r["histograms"][i]
        assert h["asterism_arcmin"] == a and h["n"] == n
        edges = np.asarray(h["edges"])
        assert edges[0] == col.min() and edges[-1] == pytest.approx(col.max(), rel=1e-12)
        assert h["counts"] == np.histogram(col, bins=edges)[0].tolist()
        assert h["median"] == pytest.approx(np.median(col), rel=1e-12)
        assert h["quartiles"] == pytest.approx(np.quantile(col, [0.25, 0.5, 0.75]), rel=1e-12)
        # the bin's representative is the profile nearest its centre
        centres = (edges[:-1] + edges[1:]) / 2
        for b, pid in enumerate(h["representative"]):
            if pid is None:
                assert h["counts"][b] == 0
                continue
            inside = (col >= edges[b]) & ((col < edges[b + 1]) | (b == len(centres) - 1))
            nearest = np.min(np.abs(col[inside] - centres[b]))
            assert abs(col[api_db.index_of(pid)] - centres[b]) == pytest.approx(nearest)
        want = [stats.percentileofscore(col, v, kind="mean") for v in col[rows]]
        assert r["percentiles"]["total_nm"][f"{a:g}"] == pytest.approx(want, rel=1e-12)
    r0 = api_db.parameters["r0_m"].to_numpy()
    assert r["percentiles"]["r0_m"] == pytest.approx(
        [stats.percentileofscore(r0, v, kind="mean") for v in r0[rows]], rel=1e-12)
    # in Strehl units (H band): the same histogram of the transformed errors
    hs = large_client.get(f"{API}/databases/default/histograms?units=H").json()["histograms"]
    strehl = np.exp(-((2 * np.pi * api_db.errors.total_nm[:, 0] / 1650.0) ** 2))
    assert hs[0]["counts"] == np.histogram(strehl, bins=np.asarray(hs[0]["edges"]))[0].tolist()
    assert hs[0]["median"] == pytest.approx(np.median(strehl), rel=1e-12)
    # the full table is still there for who asks for it
    full = large_client.get(f"{API}/databases/default/table").json()
    assert len(full["ids"]) == n and "decimated" not in full


def test_zoomed_window_sends_every_point_inside(large_client, api_db):
    r0 = api_db.parameters["r0_m"].to_numpy()
    err = api_db.errors.total_nm[:, 1]
    lo, hi = (float(v) for v in np.quantile(r0, [0.3, 0.6]))
    ylo, yhi = (float(v) for v in np.quantile(err, [0.1, 0.9]))
    q = (f"asterism={api_db.errors.asterisms_arcmin[1]:g}&x=r0_m&x_min={lo!r}&x_max={hi!r}"
         f"&y_min={ylo!r}&y_max={yhi!r}")
    r = large_client.get(f"{API}/databases/default/points?{q}").json()
    want = np.flatnonzero((r0 >= lo) & (r0 <= hi) & (err >= ylo) & (err <= yhi))
    assert 0 < want.size <= 40 and not r["decimated"]
    assert r["rows"] == want.tolist() and r["n_points"] == want.size
    few = large_client.get(f"{API}/databases/default/points?{q}&limit=5").json()
    assert few["decimated"] and len(few["rows"]) == 5 and set(few["rows"]) <= set(want.tolist())


@pytest.mark.parametrize(("query", "field"), [
    ("asterism=2&x_min=1&x_max=0.5", "x_max"),
    ("asterism=2&y_min=9&y_max=1", "y_max"),
    ("asterism=3.3", "asterism"),
    ("asterism=2&limit=41", "limit"),
    ("asterism=2&x=seeing", "x"),
    ("asterism=2&x_min=nan", "x_min"),
])
def test_points_window_bad_input_names_the_field(large_client, query, field):
    r = large_client.get(f"{API}/databases/default/points?{query}")
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"][-1] == field


def test_points_of_named_profiles(large_client, api_db):
    ids = api_db.profiles.ids
    want = [str(ids[7]), str(ids[3]), str(ids[7]), str(ids[len(ids) - 1])]
    q = "&".join(f"id={i}" for i in want)
    r = large_client.get(f"{API}/databases/default/points/of?{q}").json()
    rows = [7, 3, len(ids) - 1]  # in the order named, a repeated id once
    assert r["rows"] == rows and r["ids"] == [str(ids[i]) for i in rows] and not r["decimated"]
    err = api_db.errors.total_nm[:, 0]
    key = f"{api_db.errors.asterisms_arcmin[0]:g}"
    assert r["total_nm"][key] == pytest.approx(err[rows].tolist(), rel=1e-12)
    assert r["percentiles"]["total_nm"][key] == pytest.approx(
        [stats.percentileofscore(err, v, kind="mean") for v in err[rows]], rel=1e-12)
    bad = large_client.get(f"{API}/databases/default/points/of?id={ids[0]}&id=nope")
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["query", "id", 1]
    many = "&".join(f"id={i}" for i in ids[:41])  # over decimated_points (40)
    assert large_client.get(f"{API}/databases/default/points/of?{many}").status_code == 422
    assert large_client.get(f"{API}/databases/default/points/of").status_code == 422
