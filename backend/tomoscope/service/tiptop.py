"""TipTop as a companion: the full error budget, Strehl and PSF of one profile, by TipTop itself.

tomoscope computes the tomographic error and its propagated noise only. TipTop (PyPI
``astro-tiptop``, the optional ``tiptop`` extra: ``pip install 'tomoscope[tiptop]'``) adds the
fitting, aliasing and temporal terms and a PSF. :func:`profile_budget` writes the profile's
TipTop parameter file (:func:`tomoscope.atmosphere.formats.tiptop_ini_write.tiptop_parameter_file`),
runs TipTop's own simulation on it (``tiptop.baseSimulation``, what ``overallSimulation`` runs,
on the CPU) and reads its HO error breakdown, Strehl ratios and PSF metrics; :func:`run_ini`
does the same for any TipTop parameter file.

TipTop's terms (P3's ``errorBreakDown``): ``fitting``, ``aliasing``, ``spatio_temporal`` (the
tomographic, anisoplanatic and temporal residual together), ``servo_lag`` (its temporal part
on axis), ``tomography`` = √(spatio_temporal² − servo_lag²), ``noise`` (closed loop) and
``total`` (their quadratic sum with the small terms TipTop adds).
"""

from __future__ import annotations

import importlib.util
import math
import os
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from tomoscope.service.results import TipTopBudgetOut

EXTRA_MESSAGE = (
    "TipTop is not installed: the full error budget (fitting, aliasing, temporal terms, PSF) "
    "needs tomoscope's 'tiptop' extra: pip install 'tomoscope[tiptop]' (installs astro-tiptop)"
)
EE_RADIUS_MAS = 50.0
"""Radius of the encircled energy reported with the PSF."""

Progress = Callable[[float], None]
_LOCK = threading.Lock()
"""One TipTop run at a time: P3 keeps module-level state and uses every core on its own."""


class TipTopUnavailable(RuntimeError):
    """The ``tiptop`` extra is not installed."""

    def __init__(self) -> None:
        super().__init__(EXTRA_MESSAGE)


def available() -> bool:
    """True when TipTop (and P3, which it runs) can be imported."""
    return all(importlib.util.find_spec(m) is not None for m in ("tiptop", "p3"))


def version() -> str | None:
    """The installed astro-tiptop version, None without it."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as dist_version

    try:
        return dist_version("astro-tiptop")
    except PackageNotFoundError:
        return None


def _first(x: Any) -> float:
    return float(np.asarray(x, dtype=float).ravel()[0])


def _maybe(x: Any) -> float | None:
    try:
        v = _first(x)
    except (TypeError, ValueError, IndexError):
        return None
    return v if math.isfinite(v) else None


def run_ini(path: Path, progress: Progress | None = None) -> TipTopBudgetOut:
    """Run TipTop on the parameter file ``path`` (``.ini``) and read its budget on axis.

    Raises :class:`TipTopUnavailable` without the extra; TipTop's own errors (a parameter it
    refuses) come through as they are.
    """
    if not available():
        raise TipTopUnavailable()
    say = progress or (lambda _f: None)
    os.environ.setdefault("P3_DISABLE_GPU", "TRUE")  # CPU unless the user asked otherwise
    path = Path(path)
    t0 = time.perf_counter()
    with _LOCK:
        say(0.02)
        from tiptop.baseSimulation import baseSimulation

        say(0.1)
        with tempfile.TemporaryDirectory(prefix="tomoscope-tiptop-") as out:
            sim = baseSimulation(str(path.parent), path.stem, out, "tiptop", doConvolve=False,
                                 doPlot=False, addSrAndFwhm=True, verbose=False,
                                 getHoErrorBreakDown=True, eeRadiusInMas=EE_RADIUS_MAS)
            say(0.15)
            sim.doOverallSimulation()
            say(0.85)
            sr = fwhm = ee = None
            try:
                sim.computeMetrics()
                sr, fwhm, ee = sim.sr, sim.fwhm, sim.ee
            except Exception:  # the metrics are a summary: the budget stands without them
                pass
        say(0.95)
    f = sim.fao
    lam = float(f.freq.wvlRef)
    total = _first(f.wfeTot)
    st, lag = _first(f.wfeST), float(f.wfeS)
    tomo = _maybe(getattr(f, "wfeTomo", None))
    fw = None if fwhm is None else _maybe(fwhm)
    ee_frac = None if ee is None else _maybe(ee)
    return TipTopBudgetOut(
        science_wavelength_m=lam,
        fitting_nm=float(f.wfeFit),
        aliasing_nm=float(f.wfeAl),
        spatio_temporal_nm=st,
        servo_lag_nm=lag,
        tomography_nm=tomo if tomo is not None else math.sqrt(max(st**2 - lag**2, 0.0)),
        noise_nm=_first(f.wfeN),
        total_nm=total,
        strehl_marechal=math.exp(-((2 * math.pi * total * 1e-9 / lam) ** 2)),
        strehl_psf=None if sr is None else _maybe(sr),
        fwhm_mas=fw,
        ee_fraction=None if ee_frac is None else ee_frac / 100.0 if ee_frac > 1 else ee_frac,
        ee_radius_mas=EE_RADIUS_MAS,
        psf_pixel_mas=_maybe(getattr(f.freq, "psInMas", None)),
        psf_size=int(f.freq.nPix) if getattr(f.freq, "nPix", None) is not None else None,
        psd_step_m1=_maybe(getattr(f.freq, "PSDstep", None)),
        tiptop_version=version(),
        seconds=time.perf_counter() - t0,
    )


def profile_budget(
    heights_m: Any,
    cn2dh: Any,
    system: Any,
    *,
    asterism_arcmin: float | None = None,
    science_wavelength_m: float | None = None,
    wind_speed_m_s: Any = None,
    wind_direction_deg: Any = None,
    name: str = "profile",
    progress: Progress | None = None,
    ini_out: Path | None = None,
) -> TipTopBudgetOut:
    """TipTop's budget for one profile and system, with tomoscope's own figures beside it.

    The parameter file is the one the download writes; its ``LoopDelaySteps_HO`` is the
    system's ``noise_loop_delay_frames`` (TipTop's 2 when open loop), and tomoscope's noise is
    given in both conventions. ``ini_out`` keeps a copy of the file (written atomically).
    """
    from tomoscope.atmosphere.formats.tiptop_ini_write import (
        TIPTOP_LOOP_DELAY_FRAMES,
        tiptop_parameter_file,
    )
    from tomoscope.atomic import atomic_write
    from tomoscope.fourier import tomographic_error
    from tomoscope.fourier.system import p3_noise_gain

    if not available():
        raise TipTopUnavailable()
    theta = float(system.asterism_diameter_arcmin if asterism_arcmin is None else asterism_arcmin)
    text = tiptop_parameter_file(
        heights_m, cn2dh, system, wind_speed_m_s=wind_speed_m_s,
        wind_direction_deg=wind_direction_deg, asterism_arcmin=theta,
        science_wavelength_m=science_wavelength_m,
        header=[f"; TipTop parameter file written by tomoscope for {name}"])
    if ini_out is not None:
        with atomic_write(Path(ini_out)) as fh:
            fh.write(text.encode())
    with tempfile.TemporaryDirectory(prefix="tomoscope-tiptop-ini-") as d:
        path = Path(d) / "profile.ini"
        path.write_text(text, encoding="utf-8")
        budget = run_ini(path, progress)
    delay = (TIPTOP_LOOP_DELAY_FRAMES if system.noise_loop_delay_frames is None
             else float(system.noise_loop_delay_frames))
    open_loop = system.replace(noise_loop_delay_frames=None)
    res = tomographic_error(np.asarray(heights_m, float), np.asarray(cn2dh, float), open_loop,
                            [theta])
    tomo, noise = float(res.tomography_nm.ravel()[0]), float(res.noise_nm.ravel()[0])
    closed = noise * math.sqrt(p3_noise_gain(delay))
    budget.tomoscope = {
        "asterism_arcmin": theta,
        "tomography_nm": tomo,
        "noise_open_loop_nm": noise,
        "noise_closed_loop_nm": closed,
        "loop_delay_frames": delay,
        "total_closed_loop_nm": math.hypot(tomo, closed),
    }
    return budget
