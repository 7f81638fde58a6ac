"""Work bounds: the engine's own estimate of a request's memory and time, held to the limits.

The engine states the cost of a call before making it (:func:`tomoscope.fourier.plan.
plan_call`: the plan it will run, and that plan's memory and time); this module only compares
that statement with the limits and, when it is over them, says which field of the request
drives the cost and what value of it would fit. The field is found by asking the engine for
the plan with each adjustable field put back to the reference system's value (or the request
to one profile): the field whose change alone brings the work within the limits, the costliest
change when none does alone.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tomoscope.fourier.plan import EnginePlan, plan_call
from tomoscope.fourier.refined import FINEST_OF_REFINED
from tomoscope.fourier.system import SystemConfig
from tomoscope.service.errors import InvalidRequest, Loc
from tomoscope.service.limits import GIB, MIB, Limits

_REFERENCE = SystemConfig()


@dataclass(frozen=True)
class Estimate:
    """The engine's plan of one call and its cost: peak memory (bytes) and time (s)."""

    plan: EnginePlan
    bytes: int
    seconds: float
    chunk: int | None = None
    """Profiles per engine call when the work is a build in chunks (None: one call)."""

    @property
    def table_samples(self) -> int:
        return self.plan.n_table

    @property
    def sensed_layers(self) -> int:
        return self.plan.n_sensed

    @property
    def profiles(self) -> int:
        return self.plan.n_profiles


def estimate(heights_m: NDArray[np.float64], system: SystemConfig,
             asterisms_arcmin: NDArray[np.float64] | None = None,
             n_profiles: int = 1, plan: bool = True, chunk: int | None = None,
             finest_share: float = FINEST_OF_REFINED) -> Estimate:
    """The engine's estimate of ``tomographic_error(heights, J (n_profiles, L), system,
    asterisms)``; ``plan=False`` leaves out the set-up (phase table, interpolation plans) an
    identical earlier call has already made. With ``chunk``, the estimate of a database build
    in calls of ``chunk`` profiles (:func:`tomoscope.database.build.build_cost`).
    ``finest_share``: the least share of the refined profiles counted at the finest level (see
    :class:`tomoscope.fourier.plan.EnginePlan`)."""
    p = plan_call(heights_m, system, asterisms_arcmin, n_profiles, finest_share=finest_share)
    if chunk is not None:
        from tomoscope.database.build import build_cost

        cost = build_cost(heights_m, n_profiles, system, p.asterisms_arcmin, chunk)
        return Estimate(p, cost.bytes, cost.seconds, chunk)
    return Estimate(p, p.memory_bytes(), p.seconds(set_up=plan))


@dataclass(frozen=True)
class Fields:
    """Where the fields of a request that set its cost are (None: not the request's to change).

    ``profiles`` names the count of profiles (a list, a sample size); ``heights`` the altitudes
    (a profile's ``heights_m``; a database's are not in the request: then a stretched layer is
    put on ``system.lgs_altitude_m``); ``asterisms`` the diameters (a list gets the index of
    the widest)."""

    system: Loc = ("system",)
    profiles: Loc | None = None
    heights: Loc | None = None
    asterisms: Loc | None = None
    profiles_noun: str = "profiles"


def _size(n: float) -> str:
    if n >= GIB:
        return f"{n / GIB:.3g} GiB"
    return f"{n / MIB:.3g} MiB"


def _ast(est: Estimate) -> NDArray[np.float64]:
    return est.plan.asterisms_arcmin


def _again(est: Estimate, heights_m: NDArray[np.float64], system: SystemConfig | None = None,
           asterisms: NDArray[np.float64] | None = None, n_profiles: int | None = None
           ) -> Estimate:
    p = est.plan
    return estimate(heights_m, p.system if system is None else system,
                    _ast(est) if asterisms is None else asterisms,
                    p.n_profiles if n_profiles is None else n_profiles, chunk=est.chunk)


def over(est: Estimate, limits: Limits, max_seconds: float | None = None) -> str | None:
    """What of the limits ``est`` exceeds ('memory', 'time'), or None."""
    limit_s = limits.max_request_seconds if max_seconds is None else max_seconds
    if est.bytes > limits.max_request_bytes:
        return "memory"
    if est.seconds > limit_s:
        return "time"
    return None


def _largest_fitting(lo: int, hi: int, fits: Callable[[int], bool]) -> int | None:
    """The largest n in [lo, hi] with fits(n) (fits decreasing in n), None if not even lo."""
    if not fits(lo):
        return None
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if fits(mid):
            lo = mid
        else:
            hi = mid - 1
    return lo


def check(est: Estimate, heights_m: NDArray[np.float64], limits: Limits, fields: Fields,
          max_seconds: float | None = None, what: str = "the evaluation") -> None:
    """Refuse (:class:`InvalidRequest`, ``work_limit``) an estimate over the limits, naming the
    field that drives it and what would fit."""
    kind = over(est, limits, max_seconds)
    if kind is None:
        return
    h = np.asarray(heights_m, dtype=float)
    system = est.plan.system
    ast = _ast(est)

    def fits(e: Estimate) -> bool:
        return over(e, limits, max_seconds) is None

    # the request with one field put back to the reference's (the cheaper value)
    trials: dict[str, Estimate] = {}
    if system.dm_pitch_m < _REFERENCE.dm_pitch_m:
        trials["pitch"] = _again(est, h, system=system.replace(dm_pitch_m=_REFERENCE.dm_pitch_m))
    if system.n_lgs > _REFERENCE.n_lgs:
        trials["stars"] = _again(est, h, system=system.replace(n_lgs=_REFERENCE.n_lgs))
    if est.plan.driver_layer >= 0:
        i = est.plan.driver_layer
        trials["height"] = _again(est, np.delete(h, i)) if h.size > 1 else est
    wide = float(ast.max()) if ast.size else 0.0
    if fields.asterisms is not None and wide > _REFERENCE.asterism_diameter_arcmin:
        trials["asterism"] = _again(est, h, asterisms=np.minimum(
            ast, _REFERENCE.asterism_diameter_arcmin))
    if fields.profiles is not None and est.plan.n_profiles > 1:
        trials["profiles"] = _again(est, h, n_profiles=1)
    if kind == "memory":
        def gain(name: str) -> float:
            return est.bytes / max(trials[name].bytes, 1)
    else:
        def gain(name: str) -> float:
            return est.seconds / max(trials[name].seconds, 1e-9)
    alone = [n for n in trials if n != "profiles" and fits(trials[n])]
    if alone:
        driver = max(alone, key=gain)
    elif "profiles" in trials and fits(trials["profiles"]):
        driver = "profiles"
    elif trials:
        driver = max(trials, key=gain)
    else:
        driver = "layers"
    loc, why, fit = _explain(driver, est, h, limits, fields, fits)
    if kind == "memory":
        need = (f"would need about {_size(est.bytes)} (χ table of {est.table_samples:.3g} "
                f"samples × {est.sensed_layers} layers), over the limit of "
                f"{_size(limits.max_request_bytes)} per request")
    else:
        limit_s = limits.max_request_seconds if max_seconds is None else max_seconds
        need = f"would take about {est.seconds:.3g} s, over the limit of {limit_s:g} s"
    msg = f"{why}: {what} {need}"
    if fit:
        msg += f"; {fit}"
    raise InvalidRequest.one(loc, msg, "work_limit")


def _explain(driver: str, est: Estimate, h: NDArray[np.float64], limits: Limits,
             fields: Fields, fits: Callable[[Estimate], bool]) -> tuple[Loc, str, str]:
    """(field, why it costs, what would fit) of the driver chosen by :func:`check`."""
    p = est.plan
    system = p.system
    ast = _ast(est)
    if driver == "profiles":
        assert fields.profiles is not None
        n = _largest_fitting(1, p.n_profiles - 1,
                             lambda k: fits(_again(est, h, n_profiles=k)))
        fit = (f"at most {n} {fields.profiles_noun} fit" if n
               else f"not even one of the {fields.profiles_noun} fits")
        return fields.profiles, f"{p.n_profiles} {fields.profiles_noun}", fit
    if driver == "stars":
        k = _largest_fitting(1, system.n_lgs - 1,
                             lambda k: fits(_again(est, h, system=system.replace(n_lgs=k))))
        fit = f"at most {k} guide stars fit" if k else ""
        return (*fields.system, "n_lgs"), f"{system.n_lgs} guide stars", fit
    if driver == "pitch":
        # the pitch in steps of 1 % from the asked one up to the reference's
        top = math.ceil(100 * math.log(_REFERENCE.dm_pitch_m / system.dm_pitch_m))

        def pitch(s: int) -> float:
            return min(system.dm_pitch_m * math.exp(s / 100), _REFERENCE.dm_pitch_m)

        coarse = _largest_fitting(0, top, lambda s: not fits(_again(
            est, h, system=system.replace(dm_pitch_m=pitch(s)))))
        fit = ("" if coarse is None or coarse >= top
               else f"a pitch of {pitch(coarse + 1):.3g} m or more fits")
        return ((*fields.system, "dm_pitch_m"),
                f"a DM pitch of {system.dm_pitch_m:.3g} m controls frequencies up to "
                f"{system.cutoff_frequency:.3g} m⁻¹", fit)
    if driver == "asterism":
        wide = float(ast.max())
        k = int(np.argmax(ast))
        tenth = _largest_fitting(0, int(10 * wide), lambda t: fits(_again(
            est, h, asterisms=np.minimum(ast, t / 10.0))))
        assert fields.asterisms is not None
        loc = (*fields.asterisms, k) if ast.size > 1 else fields.asterisms
        fit = f"diameters up to {tenth / 10:g} arcmin fit" if tenth else ""
        return loc, f"an asterism of {wide:g} arcmin", fit
    if driver == "height":
        i = p.driver_layer
        hl = float(h[i]) * system.airmass
        H = system.lgs_range_m
        if H is not None and p.stretched_max_m > 2.0 * hl:
            why = (f"the layer at {h[i]:.9g} m is {H - hl:.6g} m below the LGS "
                   f"({system.lgs_altitude_m:.9g} m): the cone stretches it to "
                   f"{p.stretched_max_m:.3g} m")
        else:
            why = f"the layer at {h[i]:.9g} m is seen at {p.stretched_max_m:.3g} m"
        if fields.heights is not None:
            return (*fields.heights, i), why, ""
        if system.lgs_altitude_m is not None:
            return (*fields.system, "lgs_altitude_m"), why, ""
        return ("database",), why, ""
    loc = fields.heights if fields.heights is not None else ("database",)
    return loc, f"{p.n_sensed} sensed layers", ""

