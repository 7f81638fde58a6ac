"""Admission by the engine's own plan: the estimate against the measured peak, the refusals
naming the field that drives the cost and what would fit, the command line held to the
machine's limits and the memory gate evicting loaded databases before it refuses."""

from __future__ import annotations

import json
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from tomoscope.cli.main import main
from tomoscope.fourier import SystemConfig, levels, phase, scratch, tomographic_error
from tomoscope.fourier.plan import plan_call
from tomoscope.service import bounds, work
from tomoscope.service import tomography as service
from tomoscope.service.admission import MemoryGate, Overloaded
from tomoscope.service.errors import InvalidRequest
from tomoscope.service.limits import DEFAULT_LIMITS, Limits
from tomoscope.service.models import JobRequest

MB = 1024 * 1024
GRID = np.linspace(0.0, 20_000.0, 35)


@pytest.fixture(scope="module", autouse=True)
def prepared() -> None:
    """The plans' sizes for every number of stars made ahead, as a server's warm-up does."""
    from tomoscope.fourier.plan import prepare

    prepare()


def cold_peak(h: np.ndarray, j: np.ndarray, system: SystemConfig, ast: list[float]) -> int:
    for cache in (levels.NODES, levels.PLANS, phase.PHASES, scratch.SCRATCH):
        cache.clear()
    tracemalloc.start()
    try:
        tomographic_error(h, j, system, ast)
        return int(tracemalloc.get_traced_memory()[1])
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("system, n, ast", [
    (SystemConfig(), 1, [2.0]),
    (SystemConfig(n_lgs=12, zenith_deg=60.0), 385, [6.0]),
    (SystemConfig(n_lgs=3, lgs_altitude_m=None), 385, [0.5]),
    (SystemConfig(n_lgs=5), 1500, [1.0, 4.0]),
])
def test_the_plan_states_the_peak_within_a_factor_two(system: SystemConfig, n: int,
                                                       ast: list[float]) -> None:
    """The plan's memory is an upper bound of the measured peak and at most twice it (the old
    service-side copy of the sizes was 7-30 times above)."""
    rng = np.random.default_rng(4)
    j = rng.uniform(1e-15, 1e-13, (n, GRID.size)) * np.exp(-GRID / 8e3)
    tomographic_error(GRID, j[:2], system, ast)  # kernels loaded before the measure
    tomographic_error(GRID, j[:1], system, ast)
    est = plan_call(GRID, system, ast, n).memory_bytes()
    peak = cold_peak(GRID, j, system, ast)
    assert 0.5 * est <= peak <= est, (peak / MB, est / MB)


def test_a_profile_refined_to_the_finest_level_is_bounded_and_its_deep_plans_not_kept() -> None:
    """Two layers at 4′ with four stars refine to the finest level: the plans of the levels past
    the first two are made for it and dropped (none is left in the plan cache), and the peak
    stays within the plan's bound for a call refined to the finest level (``every_level``)."""
    from tomoscope.fourier.levels import KEPT_THROUGH
    from tomoscope.fourier.quadrature import MAX_LEVEL

    h, j = np.array([0.0, 12e3]), np.array([2e-13, 1e-13])
    system = SystemConfig(n_lgs=4)
    assert tomographic_error(h, j, system, [4.0]).level.max() == MAX_LEVEL
    peak = cold_peak(h, j, system, [4.0])
    levels_kept = {key[2] for key in levels.PLANS.keys()}
    assert levels_kept and max(levels_kept) <= KEPT_THROUGH, levels_kept
    p = plan_call(h, system, [4.0], 1)
    assert peak <= p.memory_bytes(every_level=True), (
        peak / MB, p.memory_bytes(every_level=True) / MB)


def test_an_interpolation_plan_made_in_blocks_is_the_one_made_at_once() -> None:
    """Every element of the plan made block by block equals that of one call over all nodes."""
    from tomoscope.fourier.levels import PLAN_BLOCK_ELEMENTS, interp_plan, interp_plan_of

    rng = np.random.default_rng(2)
    n, m = 3 * PLAN_BLOCK_ELEMENTS // 40 + 7, 40  # blocks of 409 nodes, the last partial
    fx, fy = rng.uniform(-2.0, 2.0, n), rng.uniform(-2.0, 2.0, n)
    vecs = rng.uniform(-1e-3, 1e-3, (m, 2))
    du, n_table = 1e-5, 1000
    whole = interp_plan(np.outer(fx, vecs[:, 0]) + np.outer(fy, vecs[:, 1]), du, n_table)
    for a, b in zip(interp_plan_of(fx, fy, vecs, du, n_table), whole, strict=True):
        assert a.dtype == b.dtype and a.flags.c_contiguous
        np.testing.assert_array_equal(a, b)


def test_the_expected_refinement_is_the_measured_share_around_the_call() -> None:
    """At a cell of the table its share, between cells the larger neighbour (the shares are
    uneven in Θ), above the table's stars the largest of any, never under the floor; the
    finest level's at least its share of the refined."""
    from tomoscope.fourier import refined
    from tomoscope.fourier import refinement_table as table

    r = table.REFINED
    floor = refined.SHARE_FLOOR
    assert refined.refined_share(6.0, 2.0, 6) == max(floor, r[6][2][5])
    assert refined.refined_share(2.5, 1.0, 7) == max(floor, r[7][0][2], r[7][0][3])
    x = 1.0 / np.cos(np.radians(30.0))  # between the rows of 0° and 45°
    assert refined.refined_share(4.0, x, 9) == max(floor, r[9][0][4], r[9][1][4])
    assert refined.refined_share(6.0, 1.0, 24) == max(r[k][0][5] for k in r)
    assert refined.refined_share(9.0, 1.0, 10) == max(floor, r[10][0][5])
    assert refined.refined_share(6.0, 1.0, 1) == floor  # none of the sample refines
    f = refined.finest_share(6.0, 2.0, 6, of_refined=0.5)
    assert f == max(0.5 * refined.refined_share(6.0, 2.0, 6), table.FINEST[6][2][5])


@pytest.mark.parametrize("stars, zenith, asterism", [(9, 45.0, 6.0), (2, 60.0, 6.0)])
def test_the_table_describes_the_engine(stars: int, zenith: float, asterism: float) -> None:
    """On profiles of the shipped database the table was not made from (another seed), the
    engine refines the share the table holds, within four binomial standard deviations."""
    from tomoscope.database.store import default_database_path, load_database
    from tomoscope.fourier import refinement_table as table
    from tomoscope.fourier.refine import START_LEVEL

    db = load_database(default_database_path())
    rows = np.sort(np.random.default_rng(77).choice(len(db), 80, replace=False))
    lv = tomographic_error(db.profiles.heights_m, db.profiles.cn2dh[rows],
                           SystemConfig(n_lgs=stars, zenith_deg=zenith), [asterism]).level
    share = float(np.mean(lv[:, 0] > START_LEVEL + 1))
    expected = table.REFINED[stars][table.ZENITH_DEG.index(zenith)][
        table.THETA_ARCMIN.index(asterism)]
    sigma = max(np.sqrt(expected * (1 - expected) / rows.size), 1.0 / rows.size)
    assert abs(share - expected) <= 4 * sigma, (share, expected)


def refused(fn, *args, **kw) -> InvalidRequest:  # type: ignore[no-untyped-def]
    t0 = time.perf_counter()
    with pytest.raises(InvalidRequest) as err:
        fn(*args, **kw)
    assert time.perf_counter() - t0 < 1.0, "a refusal is prompt"
    assert err.value.problems[0].type == "work_limit"
    return err.value


def test_the_fixed_cost_and_the_speed_are_recovered_from_two_calls() -> None:
    """Two calls on the line t = c + f w give back c and f; a short call slowed by load gives
    no negative speed nor a fixed cost above half the long call's time."""
    from tomoscope.fourier.plan import split_fixed

    c, f = 0.012, 1.7
    fixed, factor = split_fixed(c + f * 0.004, 0.004, c + f * 0.05, 0.05)
    assert fixed == pytest.approx(c) and factor == pytest.approx(f)
    fixed, factor = split_fixed(0.2, 0.004, 0.1, 0.05)  # the short one spiked
    assert fixed == pytest.approx(0.05) and factor == pytest.approx(1.0)
    fixed, factor = split_fixed(0.001, 0.004, 0.5, 0.05)  # a line through below zero
    assert fixed == 0.0 and factor == pytest.approx(10.0)


def test_a_call_of_one_profile_counts_the_node_kernels_fixed_cost() -> None:
    """One profile runs the node kernel on one thread: its estimate takes that path's fixed
    cost, a call of many the lanes' (each as the warm-up measured it)."""
    from tomoscope.fourier import plan

    k = 5
    saved = (plan.fixed_seconds(k), plan.fixed_seconds(k, serial=True))
    try:
        plan.set_fixed_seconds(k, 0.25)
        plan.set_fixed_seconds(k, 0.01, serial=True)
        one, many = (plan_call(GRID, SystemConfig(n_lgs=k), [2.0], n) for n in (1, 64))
        assert one.serial and not many.serial
        assert 2 * 0.01 <= one.seconds() < 2 * 0.25 <= many.seconds()
    finally:
        plan.set_fixed_seconds(k, saved[0])
        plan.set_fixed_seconds(k, saved[1], serial=True)


def test_a_layer_under_the_lgs_is_named_by_its_index() -> None:
    body = {"profile": {"heights_m": [0, 5000, 89_999], "cn2dh": [1e-13, 5e-14, 1e-14]}}
    exc = refused(service.parse, body)
    assert exc.problems[0].loc == ("profile", "heights_m", 2)
    assert "89999 m is 1 m below the LGS" in exc.problems[0].msg


def test_a_fine_pitch_is_named_with_the_pitch_that_fits() -> None:
    limits = Limits(max_request_bytes=24 * MB)
    body = {"profile": {"heights_m": list(GRID), "cn2dh": [1e-14] * GRID.size},
            "system": {"dm_pitch_m": 0.02}}
    exc = refused(service.parse, body, limits)
    p = exc.problems[0]
    assert p.loc == ("system", "dm_pitch_m")
    least = float(p.msg.split("a pitch of ")[1].split(" m or more fits")[0])
    ok = {**body, "system": {**body["system"], "dm_pitch_m": least * 1.02}}
    service.parse(ok, limits)  # what the refusal says fits, fits


def test_a_job_with_many_guide_stars_names_n_lgs_and_how_many_fit() -> None:
    """A job's database is not the request's to change: with 24 stars the count of stars is
    named (not the database), with the number that would fit."""
    limits = Limits(max_job_seconds=60.0)
    req = JobRequest.model_validate({"database": "default", "system": {"n_lgs": 24}})
    exc = refused(work.plan_job, req, SystemConfig(), GRID, 10_000, [1.0, 2.0, 4.0], limits)
    p = exc.problems[0]
    assert p.loc == ("system", "n_lgs")
    k = int(p.msg.split("at most ")[1].split(" guide stars fit")[0])
    assert 1 <= k < 24
    fits = JobRequest.model_validate({"database": "default", "system": {"n_lgs": k}})
    work.plan_job(fits, SystemConfig(), GRID, 10_000, [1.0, 2.0, 4.0], limits)


def test_a_sample_too_large_for_the_time_is_named_with_the_size_that_fits() -> None:
    fields = bounds.Fields(system=("body", "system"), profiles=("body", "sample"))
    limits = Limits(max_request_seconds=1.0)
    est = bounds.estimate(GRID, SystemConfig(), np.array([2.0]), n_profiles=50_000)
    exc = refused(bounds.check, est, GRID, limits, fields)
    p = exc.problems[0]
    assert p.loc == ("body", "sample")
    n = int(p.msg.split("at most ")[1].split(" ")[0])
    assert bounds.over(bounds.estimate(GRID, SystemConfig(), np.array([2.0]), n), limits) is None
    assert bounds.over(bounds.estimate(GRID, SystemConfig(), np.array([2.0]), n + 1),
                       limits) is not None


def test_the_command_line_has_no_count_limit(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    """3000 profiles in one local request run (the web API refuses more than 100)."""
    rng = np.random.default_rng(2)
    body = [{"profile": {"heights_m": list(GRID[:10]),
                         "cn2dh": list(rng.uniform(1e-15, 5e-14, 10))}} for _ in range(3000)]
    with pytest.raises(InvalidRequest):
        service.parse(body, DEFAULT_LIMITS)
    path = tmp_path / "list.json"
    path.write_text(json.dumps(body))
    assert main(["tomo", str(path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out) == 3000 and all(r["tomo_nm"] > 0 for r in out)


def test_the_command_lines_limits_are_overridden_by_flags_and_environment(
        tmp_path: Path, capsys, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "one.json"
    path.write_text(json.dumps({"profile": {"heights_m": list(GRID),
                                            "cn2dh": [1e-14] * GRID.size},
                                "system": {"n_lgs": 12, "asterism_diameter_arcmin": 6.0}}))
    assert main(["tomo", str(path), "--max-memory", "1M"]) == 2
    err = capsys.readouterr().err
    assert "work_limit" not in err and "per request" in err and "--max-memory" in err
    monkeypatch.setenv("TOMOSCOPE_MAX_REQUEST_MEMORY_BYTES", str(1 * MB))
    assert main(["tomo", str(path)]) == 2
    capsys.readouterr()
    assert main(["tomo", str(path), "--max-memory", "4G"]) == 0  # the flag wins


def test_a_build_of_a_layer_under_the_lgs_is_refused_before_it_starts(
        tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    csv = tmp_path / "high.csv"
    csv.write_text("id,0,5000,89999\np1,1e-13,5e-14,1e-14\n")
    out = tmp_path / "out.npz"
    t0 = time.perf_counter()
    assert main(["build", str(csv), "--out", str(out), "--quiet"]) == 2
    assert time.perf_counter() - t0 < 5.0
    err = capsys.readouterr().err
    assert "PROFILES.heights_m[2]" in err and "below the LGS" in err, err
    assert not out.exists()


def test_the_gate_evicts_least_recently_used_databases_before_it_refuses() -> None:
    """Loaded databases are memory the gate can free: the least recently used go first (never
    the default one), and the work is refused only when nothing is left to evict."""
    held: dict[str, np.ndarray] = {}
    order: list[str] = []

    def evict() -> bool:
        names = [k for k in order if k != "default" and k in held]
        if not names:
            return False
        del held[names[0]]
        order.remove(names[0])
        return True

    for name in ("default", "a", "b", "c"):
        held[name] = np.ones(40 * MB // 8)
        order.append(name)
    order.append(order.pop(order.index("a")))  # "a" used last
    # The process' own resident set moves with whatever other tests freed before: the gate
    # is given the held arrays as what is in use, so only its policy is under test here.
    gate = MemoryGate(130 * MB, wait_s=0.2,
                      resident=lambda: sum(a.nbytes for a in held.values()))
    gate.evictors.append(evict)
    with gate.reserve(40 * MB):
        assert set(held) == {"default", "a"}  # b and c went, oldest first
    with pytest.raises(Overloaded):
        with gate.reserve(200 * MB):
            pass
    assert set(held) == {"default"}


@pytest.mark.parametrize("general", [False, True])
def test_the_plans_slot_count_is_the_engines(general: bool) -> None:
    """The plan counts the table samples a node needs at once; the engine finds them pair by
    pair (tomoscope.fourier.slots): the same number, for 1-12 stars."""
    from tomoscope.fourier.plan import _slot_count
    from tomoscope.fourier.slots import slots

    for k in range(1, 13):
        assert _slot_count(k, general) == len(slots(SystemConfig(n_lgs=k), 2.0, general)["vecs"])
