"""The engine-backed study routes (scaling, averaging, compression) against direct calls of the
analysis functions, the database's own error table and closed forms; bad input and caching."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from fastapi.testclient import TestClient

from tomoscope.analysis._engine import engine_evaluator
from tomoscope.analysis.averaging import averaging_study
from tomoscope.analysis.compression_sweep import compression_sweep
from tomoscope.analysis.scaling import DEFAULT_DIAMETERS_ARCMIN, asterism_scaling
from tomoscope.api import contract
from tomoscope.api.routers import studies
from tomoscope.api.routers.studies import COMPRESSION_RTOL
from tomoscope.api.state import state_of

API = "/api/v1/databases/default"


def _arr(values: list[float | None]) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=float)


def _loc(r) -> list:  # type: ignore[no-untyped-def]
    assert r.status_code == 422, r.text
    return list(r.json()["detail"][0]["loc"])


# --- scaling -----------------------------------------------------------------------------------


def test_scaling_of_profiles_and_a_comparison_matches_the_analysis(session_client, api_db):
    ids = api_db.profiles.ids[[3, 40]].tolist()
    comp = api_db.comparisons[0]
    r = session_client.get(f"{API}/scaling", params={"ids": ",".join([*ids, comp.name])})
    assert r.status_code == 200, r.text
    body = r.json()
    theta = np.asarray(DEFAULT_DIAMETERS_ARCMIN, dtype=float)
    np.testing.assert_allclose(body["asterisms_arcmin"], theta)
    assert [it["id"] for it in body["items"]] == [*ids, comp.name]
    assert [it["kind"] for it in body["items"]] == ["profile", "profile", comp.kind]

    direct = asterism_scaling(api_db.profiles.heights_m, api_db.profiles.cn2dh[[3, 40]],
                              api_db.system, theta)
    for k, item in enumerate(body["items"][:2]):
        np.testing.assert_allclose(item["total_nm"], direct.errors_nm[k], rtol=1e-12)
        fit = item["fit"]
        np.testing.assert_allclose(
            [fit["alpha"], fit["beta"], fit["sigma0_nm2"]],
            [direct.alpha[k], direct.beta[k], direct.sigma0_nm[k] ** 2], rtol=1e-9)
        assert fit["flagged"] == bool(direct.flag[k])
        assert fit["max_abs_residual"] == pytest.approx(direct.max_abs_residual[k], rel=1e-9)
    dc = asterism_scaling(comp.heights_m, comp.cn2dh, api_db.system, theta)
    np.testing.assert_allclose(body["items"][2]["total_nm"], dc.errors_nm[0], rtol=1e-12)

    # Independent of the analysis: the errors at Θ = 1, 2, 4 are the database's own (built in
    # chunks by the database build), and the model is √(α Θ^β + σ0²).
    built = api_db.errors.asterisms_arcmin
    cols = [int(np.flatnonzero(np.isclose(theta, a))[0]) for a in built]
    for k, row in enumerate([3, 40]):
        got = np.asarray(body["items"][k]["total_nm"])[cols]
        np.testing.assert_allclose(got, api_db.errors.total_nm[row], rtol=1e-2)
    for item in body["items"]:
        f = item["fit"]
        model = np.sqrt(f["alpha"] * theta ** f["beta"] + f["sigma0_nm2"])
        np.testing.assert_allclose(f["model_nm"], model, rtol=1e-9)
        data_var = np.asarray(item["total_nm"]) ** 2
        resid = (data_var - model**2) / data_var
        assert f["max_abs_residual"] == pytest.approx(np.max(np.abs(resid)), rel=1e-6)
        assert f["flagged"] == (f["max_abs_residual"] > body["threshold"])


def test_scaling_defaults_to_the_comparison_profiles(session_client, api_db):
    r = session_client.get(f"{API}/scaling")
    assert r.status_code == 200, r.text
    items = r.json()["items"]
    expected = api_db.comparisons[:8]
    assert [(i["name"], i["kind"]) for i in items] == [(c.name, c.kind) for c in expected]
    for item, c in zip(items, expected, strict=True):
        # Θ = 1, 2, 4 against the comparison's own stored errors.
        theta = np.asarray(r.json()["asterisms_arcmin"])
        for j, a in enumerate(c.errors.asterisms_arcmin):
            col = int(np.flatnonzero(np.isclose(theta, a))[0])
            assert item["total_nm"][col] == pytest.approx(c.errors.total_nm[0, j], rel=1e-2)


def test_scaling_bad_ids(session_client, api_db):
    r = session_client.get(f"{API}/scaling", params={"ids": "no-such-profile"})
    assert r.status_code == 404 and "no-such-profile" in r.json()["detail"]
    many = ",".join(api_db.profiles.ids[:9].tolist())
    assert _loc(session_client.get(f"{API}/scaling", params={"ids": many})) == ["query", "ids"]
    assert _loc(session_client.get(f"{API}/scaling", params={"ids": " , "})) == ["query", "ids"]
    assert session_client.get("/api/v1/databases/nope/scaling").status_code == 404


# --- averaging ---------------------------------------------------------------------------------


def test_averaging_matches_the_analysis(session_client, api_db):
    r = session_client.get(f"{API}/averaging", params={"asterism": 2})
    assert r.status_code == 200, r.text
    body = r.json()
    col = 1
    assert api_db.errors.asterisms_arcmin[col] == 2.0
    p = api_db.parameters
    direct = averaging_study(
        api_db.profiles.heights_m, api_db.profiles.cn2dh, api_db.errors.total_nm[:, col], 2.0,
        r0_m=p["r0_m"].to_numpy(), theta0_arcsec=p["theta0_arcsec"].to_numpy(), n=50,
        system=api_db.system, ids=api_db.profiles.ids.tolist())
    assert body["n"] == list(range(1, 51))
    assert body["ids"] == direct.ids
    for kind in ("mean", "median"):
        st = direct.stats[kind]
        np.testing.assert_allclose(body[kind]["total_nm"], st["error_nm"], rtol=1e-12)
        np.testing.assert_allclose(body[kind]["r0_m"], st["r0_m"], rtol=1e-12)
        np.testing.assert_allclose(_arr(body[kind]["gl_fraction"]), st["gl_fraction"],
                                   rtol=1e-12)
    np.testing.assert_allclose(body["member_error_nm"], direct.member_error_nm)

    # N = 1: the mean of one profile is that profile, so its r0 and error are the database's.
    first = api_db.index_of(body["ids"][0])
    assert body["mean"]["r0_m"][0] == pytest.approx(p["r0_m"].iat[first], rel=1e-9)
    assert body["mean"]["total_nm"][0] == pytest.approx(api_db.errors.total_nm[first, col],
                                                        rel=1e-2)
    assert body["member_error_nm"][0] == pytest.approx(api_db.errors.total_nm[first, col])


def test_averaging_bad_parameters(session_client):
    assert _loc(session_client.get(f"{API}/averaging", params={"asterism": 3})) == [
        "query", "asterism"]
    assert _loc(session_client.get(f"{API}/averaging")) == ["query", "asterism"]
    assert _loc(session_client.get(f"{API}/averaging", params={"asterism": 1, "n": 0})) == [
        "query", "n"]
    assert session_client.get("/api/v1/databases/nope/averaging?asterism=1").status_code == 404


# --- compression -------------------------------------------------------------------------------


def test_compression_matches_the_analysis(session_client, api_db):
    n_input = int(api_db.profiles.heights_m.size)
    params = {"asterism": 1, "n_layers": f"1,3,{n_input}", "sample": 24, "seed": 5}
    r = session_client.get(f"{API}/compression", params=params)
    assert r.status_code == 200, r.text
    body = r.json()
    direct = compression_sweep(api_db.profiles.heights_m, api_db.profiles.cn2dh, [1.0],
                               n_layers=[1, 3, n_input], sample=24, seed=5,
                               evaluate=engine_evaluator(api_db.system, rtol=COMPRESSION_RTOL))
    assert body["n_layers"] == [1, 3, n_input]
    assert list(body["percentiles_nm"]) == ["10", "50", "90"]
    for i, q in enumerate(("10", "50", "90")):
        np.testing.assert_allclose(body["percentiles_nm"][q],
                                   direct.error_percentiles_nm[:, i, 0], rtol=1e-12)
        np.testing.assert_allclose(body["ratio_percentiles"][q],
                                   direct.ratio_percentiles[:, i, 0], rtol=1e-12)
    np.testing.assert_allclose(body["full_nm"], direct.reference_percentiles_nm[:, 0],
                               rtol=1e-12)
    assert body["sample_size"] == 24 and body["n_database"] == len(api_db)

    # N = the input's own number of layers keeps every layer in its own slab at its own
    # altitude: the errors are the uncompressed ones (ratio 1, up to the engine's tolerance on
    # each of the two).
    for q in ("10", "50", "90"):
        assert body["ratio_percentiles"][q][-1] == pytest.approx(1.0, abs=2 * COMPRESSION_RTOL)

    # one profile compressed the same way beside the sample: uncompressed, its error is the
    # database's; with as many layers as it has, the same again
    pid = str(api_db.profiles.ids[3])
    r = session_client.get(f"{API}/compression", params={**params, "profile": pid})
    assert r.status_code == 200, r.text
    one = r.json()["profile"]
    assert one["id"] == pid and len(one["error_nm"]) == 3
    col = int(np.flatnonzero(np.isclose(api_db.errors.asterisms_arcmin, 1.0))[0])
    stored = float(api_db.errors.total_nm[3, col])
    assert one["full_nm"] == pytest.approx(stored, rel=2 * COMPRESSION_RTOL)
    assert one["error_nm"][-1] == pytest.approx(one["full_nm"], rel=2 * COMPRESSION_RTOL)
    assert r.json()["percentiles_nm"] == body["percentiles_nm"]
    assert session_client.get(f"{API}/compression",
                              params={**params, "profile": "no-such-id"}).status_code == 404


def test_compression_defaults_and_bad_parameters(session_client, api_db, monkeypatch):
    seen = {}

    def fake(*args, **kwargs):  # type: ignore[no-untyped-def]
        seen.update(kwargs)
        raise RuntimeError("stop after the arguments are seen")

    monkeypatch.setattr(studies, "compression_sweep", fake)
    # the defaults are admitted whatever the machine's load now (the estimate scales with it):
    # this is about the arguments, the bound has tests of its own
    admitted = replace(state_of(session_client.app).limits, max_request_seconds=3600.0)
    monkeypatch.setattr(contract, "limits", lambda request: admitted)
    r = session_client.get(f"{API}/compression", params={"asterism": 0.5})
    assert r.status_code == 500
    # 100 profiles by default, all of them in a smaller database.
    assert seen["n_layers"] == [1, 2, 4, 8, 16] and seen["sample"] == min(100, len(api_db))
    for params, loc in [
        ({"asterism": 11}, ["query", "asterism"]),
        ({"asterism": -1}, ["query", "asterism"]),
        ({}, ["query", "asterism"]),
        ({"asterism": 1, "n_layers": "0,2"}, ["query", "n_layers"]),
        ({"asterism": 1, "n_layers": "a,b"}, ["query", "n_layers"]),
        ({"asterism": 1, "n_layers": "1,100000"}, ["query", "n_layers"]),
        ({"asterism": 1, "sample": 0}, ["query", "sample"]),
        ({"asterism": 1, "method": "other"}, ["query", "method"]),
    ]:
        assert _loc(session_client.get(f"{API}/compression", params=params)) == loc, params


def test_results_are_cached_per_parameters(client: TestClient, monkeypatch):
    params = {"asterism": 2, "n_layers": "1,2", "sample": 8}
    first = client.get(f"{API}/compression", params=params)
    assert first.status_code == 200, first.text

    def fail(*args, **kwargs):  # type: ignore[no-untyped-def]
        raise AssertionError("the cached answer must not be computed again")

    monkeypatch.setattr(studies, "compression_sweep", fail)
    again = client.get(f"{API}/compression", params=params)
    assert again.status_code == 200 and again.json() == first.json()
    other = client.get(f"{API}/compression", params={**params, "seed": 1})
    assert other.status_code == 500  # other parameters are computed, not served from the cache


def test_operation_ids(session_client):
    paths = session_client.get("/openapi.json").json()["paths"]
    ops = {p: paths[f"/api/v1/databases/{{db}}/{p}"]["get"]["operationId"]
           for p in ("scaling", "averaging", "compression")}
    assert ops == {"scaling": "asterism_scaling", "averaging": "averaging_study",
                   "compression": "compression_sweep"}
