"""The JSON request of ``tomoscope tomo`` and ``POST /api/v1/tomography``: parsing and answer.

A request is ``{"profile": {...}, "system": {...}}``. ``profile`` is either
``{"heights_m": [...], "cn2dh": [...]}`` (J per layer in m^(1/3)) or
``{"heights_m": [...], "fractions": [...], "r0_m": r0}`` (relative weights scaled to r0 at 500 nm,
zenith). ``system`` overrides the reference system (see :class:`SystemConfig`). Every error names
the offending field as a dotted path (``profile.cn2dh``, ``system.n_lgs``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from tomoscope.atmosphere import profile as prof
from tomoscope.fourier.engine import ENGINE_VERSION, tomographic_error
from tomoscope.fourier.system import SystemConfig, SystemConfigError

MAX_LAYERS = 2000
"""Largest number of layers accepted in one request."""


class RequestError(ValueError):
    """A malformed request; ``field`` is the dotted path of the offending field."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message


def _number_list(obj: dict[str, Any], key: str, path: str) -> np.ndarray:
    if key not in obj:
        raise RequestError(f"{path}.{key}", "missing")
    v = obj[key]
    if not isinstance(v, list) or not v:
        raise RequestError(f"{path}.{key}", "must be a non-empty list of numbers")
    if len(v) > MAX_LAYERS:
        raise RequestError(f"{path}.{key}", f"at most {MAX_LAYERS} layers")
    for i, x in enumerate(v):
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise RequestError(f"{path}.{key}[{i}]", f"must be a number, got {x!r}")
        if not math.isfinite(x):
            raise RequestError(f"{path}.{key}[{i}]", "must be finite (NaN or infinity given)")
    return np.asarray(v, dtype=float)


def parse_profile(obj: Any, path: str = "profile") -> tuple[np.ndarray, np.ndarray]:
    """Altitudes (m) and J (m^(1/3)) of a request's profile; RequestError naming the field."""
    if not isinstance(obj, dict):
        raise RequestError(path, "must be an object with heights_m and cn2dh (or fractions, r0_m)")
    if "cn2dh" in obj:
        allowed = {"heights_m", "cn2dh"}
    elif "fractions" in obj:
        allowed = {"heights_m", "fractions", "r0_m"}
    else:
        raise RequestError(f"{path}.cn2dh", "missing (give cn2dh, or fractions with r0_m)")
    for key in obj:
        if key not in allowed:
            raise RequestError(f"{path}.{key}", f"unexpected field; expected {sorted(allowed)}")
    h = _number_list(obj, "heights_m", path)
    if "cn2dh" in obj:
        j = _number_list(obj, "cn2dh", path)
        jname = "cn2dh"
    else:
        j = _number_list(obj, "fractions", path)
        jname = "fractions"
        if "r0_m" not in obj:
            raise RequestError(f"{path}.r0_m", "missing (needed with fractions)")
        r0 = obj["r0_m"]
        if isinstance(r0, bool) or not isinstance(r0, (int, float)) or not math.isfinite(r0):
            raise RequestError(f"{path}.r0_m", f"must be a finite number, got {r0!r}")
        if r0 <= 0:
            raise RequestError(f"{path}.r0_m", "must be > 0")
    if j.size != h.size:
        raise RequestError(f"{path}.{jname}", f"has {j.size} values but heights_m has {h.size}")
    if np.any(h < 0):
        raise RequestError(f"{path}.heights_m", "altitudes must be >= 0 m")
    if np.any(np.diff(h) <= 0):
        raise RequestError(
            f"{path}.heights_m", "altitudes must be strictly increasing (unsorted or duplicate)"
        )
    if np.any(j < 0):
        raise RequestError(f"{path}.{jname}", "values must be >= 0")
    if j.sum() <= 0:
        raise RequestError(f"{path}.{jname}", "total turbulence is zero")
    if jname == "fractions":
        j = prof.cn2dh_from_fractions(j, float(obj["r0_m"]))
    return h, j


def parse_system(obj: Any, path: str = "system") -> SystemConfig:
    if obj is None:
        return SystemConfig()
    try:
        return SystemConfig.from_dict(obj)
    except SystemConfigError as exc:
        field = path if exc.field == "system" else f"{path}.{exc.field}"
        raise RequestError(field, str(exc).split(": ", 1)[-1]) from None


def parse_request(obj: Any) -> tuple[np.ndarray, np.ndarray, SystemConfig]:
    """(heights_m, cn2dh, system) of one request object."""
    if not isinstance(obj, dict):
        raise RequestError("request", "must be an object with profile and system")
    for key in obj:
        if key not in ("profile", "system"):
            raise RequestError(key, "unexpected field; expected profile and system")
    if "profile" not in obj:
        raise RequestError("profile", "missing")
    h, j = parse_profile(obj["profile"])
    return h, j, parse_system(obj.get("system"))


def evaluate_request(obj: Any) -> dict[str, Any]:
    """Answer of one request: errors in nm at the science wavelength and the profile's parameters.

    Keys: ``tomo_nm`` (total), ``tomography_nm``, ``noise_nm``, ``rel_error_estimate``,
    ``r0_m``, ``theta0_arcsec``, ``heff_m``, ``gl_fraction``, ``seeing_arcsec`` (500 nm, zenith),
    ``asterism_diameter_arcmin``, ``system`` (the full configuration used), ``engine_version``.
    """
    h, j, system = parse_request(obj)
    res = tomographic_error(h, j, system)
    r0 = float(prof.r0_from_cn2dh(j))
    return {
        "tomo_nm": float(res.total_nm[0]),
        "tomography_nm": float(res.tomography_nm[0]),
        "noise_nm": float(res.noise_nm[0]),
        "rel_error_estimate": float(res.rel_error_estimate[0]),
        "r0_m": r0,
        "seeing_arcsec": float(prof.seeing_arcsec(r0)),
        "theta0_arcsec": float(prof.theta0_arcsec(j, h)),
        "heff_m": float(prof.mean_height_m(j, h)),
        "gl_fraction": float(prof.ground_fraction(j, h)),
        "asterism_diameter_arcmin": system.asterism_diameter_arcmin,
        "system": system.to_dict(),
        "engine_version": ENGINE_VERSION,
    }


def evaluate_requests(obj: Any) -> dict[str, Any] | list[dict[str, Any]]:
    """One answer for one request, a list of answers for a list (fields prefixed by ``[i].``)."""
    if isinstance(obj, list):
        if not obj:
            raise RequestError("request", "empty list")
        out = []
        for i, item in enumerate(obj):
            try:
                out.append(evaluate_request(item))
            except RequestError as exc:
                raise RequestError(f"[{i}].{exc.field}", exc.message) from None
        return out
    return evaluate_request(obj)
