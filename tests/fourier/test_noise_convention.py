"""The noise convention (``SystemConfig.noise_loop_delay_frames``): open loop by default, or the
closed-loop noise TipTop/P3 reports for a loop delay.

The closed-loop noise is checked against P3 itself: P3's Fourier model (set up by
tests/fourier/p3_reference.py to solve tomoscope's problem) run at a loop delay d reports its
noise with its own closed-loop gain; tomoscope's noise with ``noise_loop_delay_frames = d``
must be that noise (within the 0.2 % the open-loop noise agrees to, plus P3's grid).
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from tomoscope.fourier import SystemConfig, tomographic_error
from tomoscope.fourier.system import SystemConfigError
from tomoscope.service.models import TomographyRequest
from tomoscope.service.tomography import build_system


def test_default_is_open_loop_and_only_the_noise_changes() -> None:
    """Open loop is the default; the option leaves the tomographic part (and the reconstructor)
    alone and scales the noise variance only, by P3's factor (a monotone gain of the delay,
    capped beyond 3 frames)."""
    h = np.array([0.0, 5000.0, 12000.0])
    j = np.array([2e-13, 5e-14, 4e-14])
    assert SystemConfig().noise_loop_delay_frames is None
    base = tomographic_error(h, j, SystemConfig(), [2.0])
    noise = {}
    for d in (0.0, 2.0, 4.0, 10.0):
        r = tomographic_error(h, j, SystemConfig(noise_loop_delay_frames=d), [2.0])
        np.testing.assert_allclose(r.tomography_nm, base.tomography_nm, rtol=1e-12)
        np.testing.assert_allclose(r.total_nm**2, r.tomography_nm**2 + r.noise_nm**2,
                                   rtol=1e-12)
        noise[d] = float(r.noise_nm[0])
    assert noise[0.0] < noise[2.0] < noise[4.0] == noise[10.0] < float(base.noise_nm[0])


@pytest.mark.parametrize("value", [-1.0, 101.0, float("nan"), "2", True])
def test_bad_loop_delay_is_refused_naming_the_field(value: object) -> None:
    with pytest.raises(SystemConfigError, match="noise_loop_delay_frames"):
        SystemConfig.from_dict({"noise_loop_delay_frames": value})


def test_request_field() -> None:
    """The request model takes the option (null: open loop); out of range names the field."""
    req = TomographyRequest.model_validate(
        {"profile": {"heights_m": [0.0], "cn2dh": [1e-13]},
         "system": {"noise_loop_delay_frames": 2}})
    assert build_system(req.system).noise_loop_delay_frames == 2
    base = SystemConfig(noise_loop_delay_frames=2.0)
    null = TomographyRequest.model_validate(
        {"profile": {"heights_m": [0.0], "cn2dh": [1e-13]},
         "system": {"noise_loop_delay_frames": None}})
    assert build_system(null.system, base).noise_loop_delay_frames is None
    with pytest.raises(ValidationError, match="noise_loop_delay_frames"):
        TomographyRequest.model_validate(
            {"profile": {"heights_m": [0.0], "cn2dh": [1e-13]},
             "system": {"noise_loop_delay_frames": -1}})


def _p3_noise_nm(case: object, delay: float) -> float:
    """P3's own noise for ``case`` at a loop delay of ``delay`` frames (its closed-loop gain
    included: nothing divided out)."""
    from tests.fourier import p3_reference as ref

    system = case.system_config()  # type: ignore[attr-defined]
    j = case.cn2dh()  # type: ignore[attr-defined]
    h = np.asarray(case.heights_m, float)  # type: ignore[attr-defined]
    k500 = 2.0 * math.pi / 500e-9
    r0 = (0.423 * k500**2 * j.sum()) ** (-3.0 / 5.0)
    text = ref._ini_text(h, j / j.sum(), r0, system, system.asterism_diameter_arcmin, 4)
    assert "LoopDelaySteps_HO = 0" in text
    text = text.replace("LoopDelaySteps_HO = 0", f"LoopDelaySteps_HO = {delay!r}")
    with tempfile.TemporaryDirectory() as d, ref._quiet():
        path = Path(d) / "case.ini"
        path.write_text(text)
        fm = ref._model_class()(str(path), calcPSF=False, verbose=False, display=False,
                                getErrorBreakDown=False, computeFocalAnisoCov=False,
                                reduce_memory=False)
    rad2 = float(np.real(np.sum(fm.tomoscope_noise_psd[:, :, 0]))) * float(fm.freq.PSDstep) ** 2
    return math.sqrt(rad2) * system.wavelength_m * 1e9 / (2 * math.pi)


@pytest.mark.p3
@pytest.mark.parametrize("delay", [2.0, 4.0])
def test_closed_loop_noise_is_p3s(delay: float) -> None:
    from tests.fourier.p3_reference import THIN_LAYER_CASES

    case = next(c for c in THIN_LAYER_CASES if c.name == "six layers, noise 4 rad²")
    system = case.system_config().replace(noise_loop_delay_frames=delay)
    ours = tomographic_error(np.asarray(case.heights_m), case.cn2dh(), system,
                             [system.asterism_diameter_arcmin])
    assert float(ours.noise_nm[0]) == pytest.approx(_p3_noise_nm(case, delay), rel=0.005)
