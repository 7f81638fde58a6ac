"""Lists are evaluated in batches (one engine call per system and altitude grid) and answer
exactly what one-by-one evaluation answers, in the request order."""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest

from tomoscope.fourier import SystemConfig, levels, phase, scratch, tomographic_error
from tomoscope.service import bounds
from tomoscope.service import tomography as service
from tomoscope.service.errors import InvalidRequest

GRID = [0.0, 1000.0, 4000.0, 9000.0, 16000.0]


def request(seed: int, **system: object) -> dict:
    rng = np.random.default_rng(seed)
    return {"profile": {"heights_m": GRID, "cn2dh": rng.uniform(1e-15, 1e-13, 5).tolist()},
            "system": system}


def mixed() -> list[dict]:
    reqs = [request(i) for i in range(12)]  # one group of 12: the lane kernel
    reqs += [request(100 + i, n_lgs=5) for i in range(9)]  # odd K: the general kernel
    reqs += [request(200 + i, lgs_altitude_m=None, asterism_diameter_arcmin=1.0)
             for i in range(3)]
    reqs += [request(300, noise_rad2=0.0), request(301, n_lgs=4, zenith_deg=30.0)]
    reqs += [{"profile": {"heights_m": [0.0, 12000.0], "fractions": [2, 1], "r0_m": 0.1}},
             {"profile": {"heights_m": [0.0, 95000.0], "cn2dh": [2e-13, 1e-13]}}]
    order = np.random.default_rng(7).permutation(len(reqs))
    return [reqs[i] for i in order]


def test_batched_answers_equal_one_by_one_answers(monkeypatch: pytest.MonkeyPatch) -> None:
    body = mixed()
    calls: list[int] = []

    def counted(h, j, system=None, *args, **kwargs):  # type: ignore[no-untyped-def]
        calls.append(np.atleast_2d(j).shape[0])
        return tomographic_error(h, j, system, *args, **kwargs)

    monkeypatch.setattr(service, "tomographic_error", counted)
    parsed = service.parse(body)
    batched = service.evaluate(parsed)
    assert len(calls) < len(body) and max(calls) == 12  # grouped by system and grid
    for k, item in enumerate(body):
        alone = service.evaluate(service.parse([item]))[0]
        got = batched[k]
        for key in ("tomo_nm", "tomography_nm", "noise_nm", "r0_m", "theta0_arcsec",
                    "heff_m", "gl_fraction"):
            a, b = getattr(got, key), getattr(alone, key)
            assert math.isclose(a, b, rel_tol=1e-12, abs_tol=0.0), (k, key, a, b)
        assert got.system == alone.system and got.warnings == alone.warnings
    # and the same as the engine called directly for one of them
    first = body[0]
    direct = tomographic_error(np.array(GRID), np.array(first["profile"]["cn2dh"]),
                               SystemConfig(**first["system"]))
    assert math.isclose(batched[0].tomo_nm, float(direct.total_nm[0]), rel_tol=1e-12)


def test_a_bad_item_is_named_by_its_index() -> None:
    body = mixed()[:5]
    body[3] = {"profile": {"heights_m": GRID, "cn2dh": [1e-13] * 4}}
    with pytest.raises(InvalidRequest) as err:
        service.parse(body)
    assert err.value.problems[0].loc == (3, "profile", "cn2dh")
    assert str(err.value).startswith("[3].profile.cn2dh: has 4 values but heights_m has 5")


@pytest.mark.parametrize("system, n", [
    (SystemConfig(), 1),
    (SystemConfig(asterism_diameter_arcmin=6.0), 40),
    (SystemConfig(n_lgs=5), 10),
    (SystemConfig(dm_pitch_m=0.05, asterism_diameter_arcmin=1.0), 1),
])
def test_the_memory_estimate_bounds_the_measured_peak(system: SystemConfig, n: int) -> None:
    h = np.linspace(0.0, 20_000.0, 50)
    j = np.random.default_rng(3).uniform(1e-15, 1e-13, (n, h.size))
    # the bound whatever the refinement: every level's plans counted (the admission's estimate
    # counts those of the refinement expected, which rough profiles like these can pass)
    est = bounds.estimate(h, system, n_profiles=n).plan.memory_bytes(every_level=True)
    tomographic_error(h, j[:2], system)  # the kernels loaded (not the call's memory)
    tomographic_error(h, j[:1], system)
    for cache in (levels.NODES, levels.PLANS, phase.PHASES, scratch.SCRATCH):
        cache.clear()  # then the call makes its plans, tables and buffers
    tracemalloc.start()
    try:
        tomographic_error(h, j, system)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak <= est, (peak, est)
