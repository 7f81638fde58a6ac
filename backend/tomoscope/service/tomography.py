"""The tomography request: validation, work bounds and batched evaluation.

``tomoscope tomo`` and ``POST /api/v1/tomography`` both call :func:`parse` then
:func:`evaluate`, so the same body gets the same decision, the same field named and the same
numbers. A list is validated item by item (a bad item's problems carry its index) and evaluated
in groups: requests with the same system and the same altitude grid are one call of the batch
engine (a 2-D ``cn2dh``), and the answers keep the request order.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import ValidationError

from tomoscope.atmosphere import profile as prof
from tomoscope.fourier.engine import ENGINE_VERSION, tomographic_error
from tomoscope.fourier.geometry import layer_geometry
from tomoscope.fourier.system import SystemConfig, SystemConfigError
from tomoscope.service import bounds
from tomoscope.service.errors import InvalidRequest, Loc, Problem, from_validation_error
from tomoscope.service.limits import DEFAULT_LIMITS, Limits
from tomoscope.service.models import SystemIn, TomographyRequest
from tomoscope.service.results import SystemModel, TomographyResult


@dataclass
class Parsed:
    """One validated request: arrays in SI units, the full system, what the answer must say."""

    heights_m: NDArray[np.float64]
    cn2dh: NDArray[np.float64]
    system: SystemConfig
    warnings: list[str] = field(default_factory=list)
    estimate: bounds.Estimate | None = None


@dataclass
class ParsedList:
    items: list[Parsed]
    many: bool

    @property
    def estimated_bytes(self) -> int:
        """Peak of the batched evaluation: the largest group's (groups run one after another)."""
        return max((e.bytes for e in _group_estimates(self.items)), default=0)

    @property
    def estimated_seconds(self) -> float:
        return sum(e.seconds for e in _group_estimates(self.items))


_REFERENCE = SystemConfig()


@functools.lru_cache(maxsize=64)
def _system_frozen_dict(system: SystemConfig) -> tuple[tuple[str, Any], ...]:
    return tuple(system.to_dict().items())


def _system_dict(system: SystemConfig) -> dict[str, Any]:
    """``system.to_dict()``, made once per system (the items of a list share their base)."""
    return dict(_system_frozen_dict(system))


def build_system(overrides: SystemIn | None, base: SystemConfig | None = None,
                 loc: Loc = ("system",)) -> SystemConfig:
    """The full system: ``base`` (the reference system) with the overrides given."""
    given = overrides.model_dump(exclude_unset=True) if overrides is not None else {}
    # null means "the reference value", except for the LGS altitude (NGS) and the loop delay
    # (open-loop noise)
    given = {k: v for k, v in given.items()
             if v is not None or k in ("lgs_altitude_m", "noise_loop_delay_frames")}
    # the items of a list mostly give the same overrides: the system is made once for them
    # (the type is in the key, so that 2 and 2.0 stay what they were given as)
    key = tuple(sorted((k, type(v).__name__, v) for k, v in given.items()))
    return _build_system(base or _REFERENCE, key, tuple(loc))


@functools.lru_cache(maxsize=256)
def _build_system(base: SystemConfig, key: tuple[tuple[str, str, Any], ...],
                  loc: Loc) -> SystemConfig:
    values = _system_dict(base)
    given = {k: v for k, _, v in key}
    values.update(given)
    if values["subaperture_m"] > values["telescope_diameter_m"]:
        name = "subaperture_m" if "subaperture_m" in given else "telescope_diameter_m"
        raise InvalidRequest.one((*loc, name), (
            f"the subaperture ({values['subaperture_m']:g} m) is larger than the telescope "
            f"({values['telescope_diameter_m']:g} m)"))
    if values["dm_pitch_m"] > values["telescope_diameter_m"]:
        name = "dm_pitch_m" if "dm_pitch_m" in given else "telescope_diameter_m"
        raise InvalidRequest.one((*loc, name), (
            f"the DM pitch ({values['dm_pitch_m']:g} m) is larger than the telescope "
            f"({values['telescope_diameter_m']:g} m)"))
    try:
        return SystemConfig(**values)
    except SystemConfigError as exc:  # pragma: no cover - the model's ranges are narrower
        raise InvalidRequest.one((*loc, exc.field), str(exc).split(": ", 1)[-1]) from None


def layers_above_lgs(heights_m: NDArray[np.float64], system: SystemConfig) -> NDArray[np.bool_]:
    """The layers at or above the LGS along the line of sight, which the engine does not sense
    (none for NGS)."""
    return ~layer_geometry(heights_m, system).sensed


def lgs_warnings(heights_m: NDArray[np.float64], cn2dh: NDArray[np.float64],
                 system: SystemConfig) -> list[str]:
    """The documented treatment of layers at or above the LGS, said in the answer."""
    above = layers_above_lgs(heights_m, system)
    if not above.any():
        return []
    share = float(cn2dh[..., above].sum() / cn2dh.sum()) if cn2dh.ndim == 1 else float("nan")
    n = int(above.sum())
    return [
        f"{n} layer{'s' if n > 1 else ''} at or above the LGS altitude "
        f"({system.lgs_altitude_m:g} m), {100 * share:.3g} % of the turbulence: the guide stars "
        "do not sense them, so they count whole in the tomographic error (the cone model of "
        "TipTop/P3, docs/design.md#lgs-cone)"
    ]


def _check_profile(req: TomographyRequest, limits: Limits) -> tuple[NDArray[np.float64],
                                                                     NDArray[np.float64]]:
    p = req.profile
    loc: Loc = ("profile",)
    if p.cn2dh is None and p.fractions is None:
        raise InvalidRequest.one((*loc, "cn2dh"), "missing: give cn2dh, or fractions with r0_m",
                                 "missing")
    if p.cn2dh is not None and p.fractions is not None:
        raise InvalidRequest.one((*loc, "fractions"), "give cn2dh or fractions, not both")
    if p.cn2dh is not None and p.r0_m is not None:
        raise InvalidRequest.one((*loc, "r0_m"), "r0_m goes with fractions, not with cn2dh")
    name = "cn2dh" if p.cn2dh is not None else "fractions"
    values = p.cn2dh if p.cn2dh is not None else p.fractions
    assert values is not None
    for key, v in (("heights_m", p.heights_m), (name, values)):
        if len(v) > limits.max_layers:
            raise InvalidRequest.one((*loc, key), (
                f"{len(v)} layers, more than the limit of {limits.max_layers}"), "too_long")
    h = np.asarray(p.heights_m, dtype=float)
    j = np.asarray(values, dtype=float)
    if j.size != h.size:
        raise InvalidRequest.one((*loc, name), (
            f"has {j.size} values but heights_m has {h.size}"))
    if h.size > 1 and not (h[1:] > h[:-1]).all():
        i = int(np.flatnonzero(~(h[1:] > h[:-1]))[0]) + 1
        raise InvalidRequest.one((*loc, "heights_m", i), (
            f"altitudes must be strictly increasing: {h[i]:g} m follows {h[i - 1]:g} m"))
    if not j.sum() > 0:
        raise InvalidRequest.one((*loc, name), "total turbulence is zero")
    if name == "fractions":
        if p.r0_m is None:
            raise InvalidRequest.one((*loc, "r0_m"), "missing: needed with fractions", "missing")
        j = np.asarray(prof.cn2dh_from_fractions(j, p.r0_m), dtype=float)
    return h, j


_FIELDS = bounds.Fields(system=("system",), heights=("profile", "heights_m"),
                        asterisms=("system", "asterism_diameter_arcmin"))
"""Where a tomography request's costly fields are (the list index is prefixed by the caller)."""


def parse_one(obj: Any, limits: Limits = DEFAULT_LIMITS,
              base: SystemConfig | None = None,
              estimates: dict[tuple[Any, ...], Any] | None = None) -> Parsed:
    """One request object, validated and bounded (:class:`InvalidRequest` naming the field).
    ``estimates`` keeps what depends only on the system and the altitude grid (the work
    estimate, what its bound would blame, whether layers are above the LGS) for the items
    already seen: the items of a list mostly share them."""
    if not isinstance(obj, dict):
        raise InvalidRequest.one((), "must be an object {profile, system} (or a list of them)",
                                 "model_type")
    try:
        req = TomographyRequest.model_validate(obj)
    except ValidationError as exc:
        raise from_validation_error(exc) from None
    h, j = _check_profile(req, limits)
    system = build_system(req.system, base)
    key = (system, h.tobytes())
    seen = estimates.get(key) if estimates is not None else None
    if seen is None:
        est = bounds.estimate(h, system)
        bounds.check(est, h, limits, _FIELDS)
        seen = (est, bool(layers_above_lgs(h, system).any()))
        if estimates is not None:
            estimates[key] = seen
    est, above = seen
    return Parsed(h, j, system, lgs_warnings(h, j, system) if above else [], est)


def parse(obj: Any, limits: Limits = DEFAULT_LIMITS) -> ParsedList:
    """A request or a list of them; every bad item is named by its index."""
    if not isinstance(obj, list):
        return ParsedList([parse_one(obj, limits)], many=False)
    if not obj:
        raise InvalidRequest.one((), "empty list: give at least one request", "too_short")
    if (limits.max_profiles_per_request is not None
            and len(obj) > limits.max_profiles_per_request):
        raise InvalidRequest.one((), (
            f"{len(obj)} requests, more than the limit of {limits.max_profiles_per_request}"),
            "too_long")
    items: list[Parsed] = []
    problems: list[Problem] = []
    estimates: dict[tuple[Any, ...], Any] = {}
    for i, item in enumerate(obj):
        try:
            items.append(parse_one(item, limits, estimates=estimates))
        except InvalidRequest as exc:
            problems.extend(exc.at((i,)).problems)
    if problems:
        raise InvalidRequest(problems)
    out = ParsedList(items, many=True)
    peak = out.estimated_bytes
    if peak > limits.max_request_bytes:
        raise InvalidRequest.one((), (
            f"{len(obj)} requests: the list would need about {peak / 2**20:.4g} MiB, over the "
            f"limit of {limits.max_request_bytes / 2**20:.4g} MiB per request; send fewer at "
            "once"), "work_limit")
    secs = out.estimated_seconds
    if secs > limits.max_request_seconds:
        fit = max(int(len(obj) * limits.max_request_seconds / secs), 1)
        raise InvalidRequest.one((), (
            f"{len(obj)} requests: the list would take about {secs:.3g} s to evaluate, over "
            f"the limit of {limits.max_request_seconds:g} s per request; about {fit} at once "
            "fit"), "work_limit")
    return out


def _groups(items: list[Parsed]) -> dict[tuple[Any, ...], list[int]]:
    groups: dict[tuple[Any, ...], list[int]] = {}
    for i, it in enumerate(items):
        key = (it.system, it.heights_m.tobytes())
        groups.setdefault(key, []).append(i)
    return groups


def _group_estimates(items: list[Parsed]) -> list[bounds.Estimate]:
    out = []
    for rows in _groups(items).values():
        first = items[rows[0]]
        out.append(bounds.estimate(first.heights_m, first.system, n_profiles=len(rows)))
    return out


def evaluate(parsed: ParsedList, cancelled: Any = None) -> list[TomographyResult]:
    """Answers in request order; requests sharing a system and an altitude grid are one engine
    call (each profile is refined on its own, so the numbers are those of
    one-by-one evaluation to rounding). ``cancelled`` is asked between the engine's chunks
    (``tomoscope.fourier.engine.Cancelled`` when it answers true)."""
    items = parsed.items
    out: list[TomographyResult | None] = [None] * len(items)
    for rows in _groups(items).values():
        first = items[rows[0]]
        h, system = first.heights_m, first.system
        j = np.stack([items[i].cn2dh for i in rows])
        res = tomographic_error(h, j, system, cancelled=cancelled)
        r0 = np.asarray(prof.r0_from_cn2dh(j), dtype=float)
        seeing = np.asarray(prof.seeing_arcsec(r0), dtype=float)
        theta0 = np.asarray(prof.theta0_arcsec(j, h), dtype=float)
        heff = np.asarray(prof.mean_height_m(j, h), dtype=float)
        glf = np.asarray(prof.ground_fraction(j, h), dtype=float)
        sys_model = SystemModel(**system.to_dict())
        for q, i in enumerate(rows):
            out[i] = TomographyResult(
                tomo_nm=float(res.total_nm[q, 0]),
                total_nm=float(res.total_nm[q, 0]),
                tomography_nm=float(res.tomography_nm[q, 0]),
                noise_nm=float(res.noise_nm[q, 0]),
                rel_error_estimate=float(res.rel_error_estimate[q, 0]),
                r0_m=float(r0[q]), seeing_arcsec=float(seeing[q]),
                theta0_arcsec=float(theta0[q]), heff_m=float(heff[q]),
                gl_fraction=float(glf[q]),
                asterism_diameter_arcmin=system.asterism_diameter_arcmin,
                system=sys_model, engine_version=ENGINE_VERSION,
                warnings=items[i].warnings,
            )
    return [r for r in out if r is not None]


def answer(parsed: ParsedList, results: list[TomographyResult]) -> Any:
    """The JSON answer: one object for one request, a list for a list."""
    dumped = [r.model_dump(mode="json") for r in results]
    return dumped if parsed.many else dumped[0]
