"""tomoscope against TipTop's own run: tomography and noise, per profile and asterism.

For each profile and asterism diameter Θ, the profile's TipTop parameter file is written as the
download writes it (``tiptop_parameter_file``: 6 LGS at 90 km on a circle of diameter Θ, the
reference system, winds and directions from the profile where known, ``LoopDelaySteps_HO = 2``)
and TipTop 1.6.0 runs it (``tiptop.baseSimulation`` with its HO error breakdown: what
``tiptop.overallSimulation`` runs). TipTop's tomography is its ``wfeTomo`` = √(spatio-temporal² −
servo-lag²), its noise ``wfeN``. tomoscope's figures are the engine's for the same system, with
the noise in TipTop's closed-loop convention (``noise_loop_delay_frames = 2``, the option that
aligns them) and open loop (the default).

Hypotheses for the residual tomography difference are tested on two profiles, each changing one
thing from the exported file (``--hypotheses``): no wind (TipTop's tomography is then its whole
spatio-temporal term, no servo-lag cross terms), the DM projection over the whole controlled
square (P3 masks it with a circle k ≤ kc even for ``AoArea = 'square'``; patched as in
tests/fourier/p3_reference.py), a PSD grid of 1/(4D) instead of TipTop's 1/(2D), TipTop's default
of 10 reconstructed layers, natural guide stars (no cone) in both tools; then all of wind, square
and grid together.

    PYTHONPATH=backend python benchmarks/tiptop_comparison.py [--cache results.json] [--quick]

Each TipTop run is cached in the JSON file given (by its inputs), so printing the tables again
is quick; without ``--cache`` everything is run (57 TipTop runs, tens of minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import ast
import configparser
import contextlib
import hashlib
import io
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from common import machine

os.environ.setdefault("P3_DISABLE_GPU", "TRUE")

ASTERISMS = (1.0, 2.0, 4.0)
TIPTOP_PROFILES = ("HarmoniLTAO_1", "HarmoniLTAO_2", "MUSE_LTAO")
"""Profiles from TipTop's own example files (``tiptop/perfTest/*.ini``), 10 layers each, with
their wind speeds and directions."""
ESO = ("eso35-median", "eso35-q1", "eso35-q2", "eso35-q3", "eso35-q4")
HYPOTHESIS_PROFILES = ("HarmoniLTAO_1", "eso35-median")
"""A 10-layer profile with winds and directions, and a 35-layer one (where TipTop's default of
10 reconstructed layers compresses the prior)."""


def _profiles() -> dict[str, dict[str, Any]]:
    import tiptop

    from tomoscope.atmosphere.formats.tiptop_ini import read_tiptop_ini
    from tomoscope.atmosphere.reference import reference_profile

    out: dict[str, dict[str, Any]] = {}
    for name in ESO:
        p = reference_profile(name)
        out[name] = {"h": np.asarray(p.heights_m, float), "j": np.asarray(p.cn2dh, float),
                     "ws": np.asarray(p.wind_speed_m_s, float), "wd": None}
    folder = Path(tiptop.__file__).parent / "perfTest"
    for name in TIPTOP_PROFILES:
        path = folder / f"{name}.ini"
        raw = read_tiptop_ini(path)
        cp = configparser.ConfigParser(inline_comment_prefixes=(";", "#"))
        cp.optionxform = str  # type: ignore[assignment,method-assign]
        cp.read(path)
        atm = cp["atmosphere"]
        heights = np.asarray(ast.literal_eval(atm["Cn2Heights"]), float)
        order = np.argsort(heights, kind="stable")
        wd = np.asarray(ast.literal_eval(atm["WindDirection"]), float)[order]
        assert raw.wind_speed_m_s is not None
        out[name] = {"h": raw.heights_m, "j": raw.cn2dh[0], "ws": raw.wind_speed_m_s[0], "wd": wd}
    return out


def _edit(text: str, section: str, key: str, value: str) -> str:
    """The parameter file with ``key`` of ``[section]`` set to ``value`` (added if absent)."""
    lines, out, inside, done = text.splitlines(), [], False, False
    for line in lines:
        s = line.strip()
        if s.startswith("["):
            if inside and not done:
                out.append(f"{key} = {value}")
                done = True
            inside = s == f"[{section}]"
        elif inside and s.split("=")[0].strip() == key:
            out.append(f"{key} = {value}")
            done = True
            continue
        out.append(line)
    if inside and not done:
        out.append(f"{key} = {value}")
    return "\n".join(out) + "\n"


def _square_dm() -> contextlib.AbstractContextManager[None]:
    """P3's DM projection built over the whole controlled square (as the P3 agreement harness)."""
    from p3.aoSystem.fourierModel import fourierModel

    original = fourierModel.spatialReconstructor

    def widened(self: Any, *args: Any, **kwargs: Any) -> Any:
        kc = self.freq.kc_
        self.freq.kc_ = kc * math.sqrt(2.0) * (1.0 + 1e-9)
        try:
            return original(self, *args, **kwargs)
        finally:
            self.freq.kc_ = kc

    @contextlib.contextmanager
    def patch() -> Any:
        fourierModel.spatialReconstructor = widened
        try:
            yield
        finally:
            fourierModel.spatialReconstructor = original

    return patch()


def _run_tiptop(text: str, square_dm: bool) -> dict[str, float]:
    from tiptop.baseSimulation import baseSimulation

    with tempfile.TemporaryDirectory() as d:
        (Path(d) / "case.ini").write_text(text)
        ctx = _square_dm() if square_dm else contextlib.nullcontext()
        t0 = time.perf_counter()
        with ctx, contextlib.redirect_stdout(io.StringIO()):
            sim = baseSimulation(d, "case", d, "out", doConvolve=False, doPlot=False,
                                 addSrAndFwhm=False, verbose=False, getHoErrorBreakDown=True)
            sim.doOverallSimulation()
        f = sim.fao
        return {"tomography_nm": float(np.ravel(f.wfeTomo)[0]),
                "noise_nm": float(np.ravel(f.wfeN)[0]),
                "spatio_temporal_nm": float(np.ravel(f.wfeST)[0]),
                "servo_lag_nm": float(f.wfeS), "psd_step": float(f.freq.PSDstep),
                "seconds": time.perf_counter() - t0}


def _case(prof: dict[str, Any], theta: float, variant: str) -> tuple[str, Any, bool]:
    """(parameter file, tomoscope system, square-DM patch) of one case and variant."""
    from tomoscope.atmosphere.formats.tiptop_ini_write import tiptop_parameter_file
    from tomoscope.fourier import SystemConfig

    system = SystemConfig(asterism_diameter_arcmin=theta, noise_loop_delay_frames=2.0)
    parts = set(variant.split("+")) - {"export"}
    if "ngs" in parts:
        system = system.replace(lgs_altitude_m=None)
    ws = np.zeros_like(prof["ws"]) if "wind0" in parts else prof["ws"]
    text = tiptop_parameter_file(prof["h"], prof["j"], system, wind_speed_m_s=ws,
                                 wind_direction_deg=prof["wd"], asterism_arcmin=theta)
    if "grid4" in parts:
        d = system.telescope_diameter_m
        ps = system.wavelength_m / (4 * d) * 180 / math.pi * 3600e3
        text = _edit(text, "sensor_science", "PixelScale", repr(ps))
        text = _edit(text, "sensor_science", "FieldOfView", "512")
    if "layers10" in parts:
        text = _edit(text, "DM", "NumberReconstructedLayers", "10")
    return text, system, "square" in parts


def _tomoscope(prof: dict[str, Any], system: Any) -> dict[str, float]:
    from tomoscope.fourier import tomographic_error

    closed = tomographic_error(prof["h"], prof["j"], system, [system.asterism_diameter_arcmin])
    opened = tomographic_error(prof["h"], prof["j"],
                               system.replace(noise_loop_delay_frames=None),
                               [system.asterism_diameter_arcmin])
    return {"tomography_nm": float(closed.tomography_nm.ravel()[0]),
            "noise_nm": float(closed.noise_nm.ravel()[0]),
            "noise_open_nm": float(opened.noise_nm.ravel()[0]),
            "rel_error_estimate": float(closed.rel_error_estimate.ravel()[0])}


def _pct(a: float, b: float) -> str:
    return f"{100 * (a / b - 1):+.1f} %" if b else "n/a"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, default=None, help="JSON file of TipTop runs")
    ap.add_argument("--quick", action="store_true", help="2 profiles, no hypotheses")
    ap.add_argument("--no-hypotheses", action="store_true")
    args = ap.parse_args(argv)
    from importlib.metadata import version

    cache: dict[str, Any] = {}
    if args.cache is not None and args.cache.is_file():
        cache = json.loads(args.cache.read_text())
    profiles = _profiles()
    names = list(profiles) if not args.quick else list(HYPOTHESIS_PROFILES)

    def run(name: str, theta: float, variant: str) -> dict[str, Any]:
        text, system, square = _case(profiles[name], theta, variant)
        key = hashlib.sha256(f"{text}|{square}".encode()).hexdigest()[:20]
        if key not in cache:
            print(f"  TipTop: {name} {theta:g}' {variant} ...", file=sys.stderr, flush=True)
            cache[key] = _run_tiptop(text, square)
            if args.cache is not None:
                args.cache.write_text(json.dumps(cache, indent=1))
        return {"tiptop": cache[key], "tomoscope": _tomoscope(profiles[name], system)}

    print(f"TipTop {version('astro-tiptop')}, P3 {version('astro-p3')}; machine: {machine()}")
    print()
    print("| profile | layers | Θ (′) | tomography nm (ts / TipTop) | diff | noise nm, closed loop "
          "(ts / TipTop) | diff | ts noise open loop nm |")
    print("|---|---|---|---|---|---|---|---|")
    for name in names:
        for theta in ASTERISMS:
            r = run(name, theta, "export")
            ts, tt = r["tomoscope"], r["tiptop"]
            print(f"| {name} | {profiles[name]['h'].size} | {theta:g} | "
                  f"{ts['tomography_nm']:.1f} / {tt['tomography_nm']:.1f} | "
                  f"{_pct(ts['tomography_nm'], tt['tomography_nm'])} | "
                  f"{ts['noise_nm']:.1f} / {tt['noise_nm']:.1f} | "
                  f"{_pct(ts['noise_nm'], tt['noise_nm'])} | {ts['noise_open_nm']:.1f} |")
    if args.quick or args.no_hypotheses:
        return 0
    print()
    variants = [("export", "the exported file"), ("wind0", "winds 0"),
                ("square", "DM projection over the square"), ("grid4", "PSD step 1/(4D)"),
                ("layers10", "10 reconstructed layers"), ("ngs", "NGS, no cone (both tools)"),
                ("wind0+square+grid4", "winds 0 + square + 1/(4D)")]
    print("Hypotheses (one change at a time from the exported file, then three together):")
    print()
    print("| profile | change | Θ (′) | tomography nm (ts / TipTop) | diff "
          "| noise nm (ts / TipTop) | diff | TipTop servo-lag nm | PSD step m⁻¹ |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in HYPOTHESIS_PROFILES:
        for variant, label in variants:
            for theta in ASTERISMS:
                r = run(name, theta, variant)
                ts, tt = r["tomoscope"], r["tiptop"]
                print(f"| {name} | {label} | {theta:g} | {ts['tomography_nm']:.1f} / "
                      f"{tt['tomography_nm']:.1f} | "
                      f"{_pct(ts['tomography_nm'], tt['tomography_nm'])} | "
                      f"{ts['noise_nm']:.1f} / {tt['noise_nm']:.1f} | "
                      f"{_pct(ts['noise_nm'], tt['noise_nm'])} | {tt['servo_lag_nm']:.1f} | "
                      f"{tt['psd_step']:.5f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
