"""Agreement of tomoscope's Fourier engine with TipTop's Fourier model P3 (astro-p3, CPU).

P3 is run by :func:`tests.fourier.p3_reference.p3_tomography`, set up to solve tomoscope's problem:

- true number of reconstructed layers (``NumberReconstructedLayers`` = L; P3's default of 10
  equivalent layers would give a different, sub-optimal reconstructor);
- square controlled area (``AoArea = 'square'``) *and* the DM projection widened from P3's circle
  ``k <= kc`` to the whole square, otherwise P3 leaves the corners uncorrected;
- no closed-loop noise gain: P3 multiplies the tomographic noise PSD by
  ``min(0.8, 0.4 + 0.1333 delay)²``; the delay is 0 frames and that factor (0.16) is divided out;
- ``NoiseVariance`` at the science wavelength (``system.noise_rad2_at_science``);
- no wind (no servo lag), aliasing skipped, only the tomographic (spatio-temporal) and noise PSDs
  read and integrated over the square (Σ PSD × step², rad² → nm by λ/2π);
- a grid of N × N equal cells tiling the square (odd N, step about 1/(F D)): F = 4 for the ESO
  35-layer profiles, F = 8 or 16 for the thin-layer profiles, chosen by the convergence study in
  docs/validation.md. The two-layer and near-degenerate profiles with noise need F = 16: their
  tomographic part is a narrow peak at f ≈ 0.001-0.003 m⁻¹ (below 1/(8 D)), where the noise hides
  the turbulence from the wavefront sensors; at F = 8 P3 misses 10-30 % of it.

What is checked, for every case: the total within 1 % of P3's; each part (tomographic, noise)
within 1 % of P3's where it carries at least a quarter of the total variance, otherwise its
variance within 2 % of the total variance (1 % of the total in nm): a small part is held to what it
contributes. Where P3's own grid is known not to reach 1 % on a part the test says so:
at F = 4 P3's propagated noise on the 35-layer profiles is about 1.5 % low (it converges from
below as the grid is refined: 75.52, 76.38, 76.67 nm at F = 4, 6, 8 for the median at 4′), so that
part is held to 2 % there; the total and the tomographic part are within 0.3 % of P3's F = 8.

Profiles at or above the LGS altitude are not used: P3 leaves unsensed layers without the piston
filter, tomoscope filters them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tomoscope.atmosphere.reference import ESO35_NAMES, reference_profile
from tomoscope.fourier import SystemConfig, tomographic_error

from .p3_reference import (
    ESO35_STEP_FACTOR,
    ESO35_THETAS_ARCMIN,
    THIN_LAYER_CASES,
    ThinLayerCase,
    p3_tomography,
)

# astro-p3 missing: these tests fail under CI=true and are skipped elsewhere (tests/conftest.py,
# for every test marked p3).
pytestmark = [pytest.mark.p3, pytest.mark.timeout(900)]

TOTAL_RTOL = 0.01
PART_RTOL = 0.01
ESO35_NOISE_RTOL = 0.02
"""P3's noise at 1/(4 D) on 35 layers is about 1.5 % low (grid); see the module docstring."""


def _check(engine: dict[str, float], p3: dict[str, float], noise_rtol: float = PART_RTOL) -> None:
    total = p3["total_nm"]
    assert engine["total_nm"] == pytest.approx(total, rel=TOTAL_RTOL), (
        f"total: tomoscope {engine['total_nm']:.3f} nm, P3 {total:.3f} nm "
        f"({100 * (engine['total_nm'] / total - 1):+.2f} %)"
    )
    for part, rtol in (("tomography_nm", PART_RTOL), ("noise_nm", noise_rtol)):
        e, p = engine[part], p3[part]
        if p**2 >= 0.25 * total**2:
            assert e == pytest.approx(p, rel=rtol), (
                f"{part}: tomoscope {e:.3f} nm, P3 {p:.3f} nm ({100 * (e / p - 1):+.2f} %)"
            )
        else:
            assert abs(e**2 - p**2) <= 2 * TOTAL_RTOL * total**2, (
                f"{part}: tomoscope {e:.3f} nm, P3 {p:.3f} nm; the variance difference is "
                f"{100 * abs(e**2 - p**2) / total**2:.2f} % of the total variance"
            )


def _engine(
    heights_m: np.ndarray, cn2dh: np.ndarray, system: SystemConfig, thetas: tuple[float, ...]
) -> list[dict[str, float]]:
    r = tomographic_error(heights_m, cn2dh, system, list(thetas))
    return [
        {
            "total_nm": float(r.total_nm[i]),
            "tomography_nm": float(r.tomography_nm[i]),
            "noise_nm": float(r.noise_nm[i]),
        }
        for i in range(len(thetas))
    ]


@pytest.mark.parametrize("name", ESO35_NAMES)
def test_eso35_profiles(name: str) -> None:
    p = reference_profile(name)
    system = SystemConfig()
    assert p.heights_m.max() < system.lgs_altitude_m  # P3 and tomoscope differ above H
    engine = _engine(p.heights_m, p.cn2dh, system, ESO35_THETAS_ARCMIN)
    for theta, eng in zip(ESO35_THETAS_ARCMIN, engine, strict=True):
        ref = p3_tomography(p.heights_m, p.cn2dh, system, ESO35_STEP_FACTOR, theta)
        _check(eng, ref, noise_rtol=ESO35_NOISE_RTOL)


# Noise-free profiles of a few discrete layers are ill-conditioned: where layers cannot be told
# apart the residual peaks with a width set by the regularisation, which differs between the two
# codes (P3: 1e-12 × the largest diagonal term; tomoscope: 1e-9 × Σ J sensed). tomoscope agrees
# with its own converged uniform-grid reference on the first case (177.33 nm both); on the second
# even that reference has not converged at 1024² (214.9 nm at 512², 207.2 nm at 1024²). For these
# two the test holds the disagreement to what was measured (tomoscope / P3 of the total: 0.978 and
# 0.939 with astro-p3 1.6 at the grids of p3_reference), within ±1.5 points: a change of either
# code's answer beyond that fails, as does an agreement within 1 % (then this list is wrong).
KNOWN_DIFFERENCES: dict[str, tuple[float, float, str]] = {
    "four layers, 3 LGS, no noise": (
        0.963, 0.993, "noise-free: the answer depends on the regularisation floor"),
    "five layers, 4 NGS, no noise": (
        0.924, 0.954, "noise-free: neither code's grid has converged"),
}


@pytest.mark.parametrize("case", THIN_LAYER_CASES, ids=[c.name for c in THIN_LAYER_CASES])
def test_thin_layer_profiles(case: ThinLayerCase) -> None:
    system = case.system_config()
    h = np.asarray(case.heights_m)
    if system.lgs_altitude_m is not None:
        assert h.max() < system.lgs_altitude_m
    (eng,) = _engine(h, case.cn2dh(), system, (case.theta_arcmin,))
    ref = p3_tomography(h, case.cn2dh(), system, case.step_factor, case.theta_arcmin)
    if system.noise_rad2 == 0:
        # Without noise nothing is propagated, in either model.
        assert eng["noise_nm"] == 0.0 and ref["noise_nm"] == 0.0
    if case.name not in KNOWN_DIFFERENCES:
        _check(eng, ref)
        return
    lo, hi, why = KNOWN_DIFFERENCES[case.name]
    ratio = eng["total_nm"] / ref["total_nm"]
    assert lo <= ratio <= hi, (
        f"{why}: tomoscope {eng['total_nm']:.3f} nm, P3 {ref['total_nm']:.3f} nm, ratio "
        f"{ratio:.4f} outside the measured band [{lo}, {hi}]")
    assert abs(ratio - 1) > TOTAL_RTOL, "the codes now agree: move the case out of the list"


def test_harness_reproduces_a_closed_form_limit() -> None:
    """One layer, no noise: perfect tomography, so P3 (as set up) must give ~0 error.

    Guards the harness itself: a wrong DM mask (P3's circle) would leave the corners of the square
    uncorrected, and a wrong noise or layer set-up would leave a residual.
    """
    system = SystemConfig(noise_rad2=0.0)
    j = 3.3e-13
    ref = p3_tomography([5000.0], [j], system, psd_step_factor=2.5)
    # open-loop turbulence in the square, for scale: 0.0229 · 0.423 k² J ∫∫ (f² + 1/L0²)^(-11/6)
    k = 2 * math.pi / system.wavelength_m
    f = np.linspace(-1, 1, 401)[:-1] + 1 / 400
    fx, fy = np.meshgrid(f, f)
    vk = (fx**2 + fy**2 + 1 / system.outer_scale_m**2) ** (-11 / 6)
    open_loop = 0.0229 * 0.423 * k**2 * j * np.sum(vk) * 0.005**2
    open_loop_nm = math.sqrt(open_loop) * system.wavelength_m * 1e9 / (2 * math.pi)
    assert open_loop_nm > 100.0
    assert ref["total_nm"] < 1e-3 * open_loop_nm
