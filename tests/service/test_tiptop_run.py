"""TipTop itself on the parameter file tomoscope exports (the ``tiptop`` extra).

One small TipTop run (an 8 m telescope, so P3's grid is small) shared by the module, through
``tomoscope tiptop FILE --json``: the downloaded file with its science wavelength edited to K,
as a user would for a K-band Strehl.
TipTop's noise must stay what the file states tomoscope's is (nm do not depend on the science
wavelength); a file giving the noise as a ``NoiseVariance`` would have P3 take it at K and
report (2.2 / 0.5) times more.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from tomoscope.api import downloads
from tomoscope.cli.main import main
from tomoscope.fourier import SystemConfig, tomographic_error

pytestmark = pytest.mark.tiptop

SYSTEM = SystemConfig(telescope_diameter_m=8.0, n_lgs=4, asterism_diameter_arcmin=1.0)
HEIGHTS = np.array([0.0, 4000.0, 11000.0])
CN2DH = np.array([2.4e-13, 5e-14, 6e-14])
WIND = np.array([6.0, 12.0, 25.0])
STATED = re.compile(r"tomography ([0-9.]+) nm, noise [0-9.]+ nm \(open loop; ([0-9.]+) nm in "
                    r"TipTop's closed-loop convention")


def _to_k_band(text: str) -> str:
    """The edit a user makes: ``[sources_science] Wavelength`` to 2.2 µm, nothing else."""
    head, tail = text.split("[sources_science]\n", 1)
    tail = re.sub(r"^Wavelength = .*$", "Wavelength = [2.2e-06]", tail, count=1, flags=re.M)
    return head + "[sources_science]\n" + tail


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, object]:
    r = tomographic_error(HEIGHTS, CN2DH, SYSTEM, [1.0])
    errors = [{"asterism_arcmin": 1.0, "tomography_nm": float(r.tomography_nm[0]),
               "noise_nm": float(r.noise_nm[0]), "total_nm": float(r.total_nm[0])}]
    text = downloads.profile_ini({"id": "three", "time": "", "night": ""}, HEIGHTS, CN2DH,
                                 SYSTEM, WIND, [1.0], errors=errors).decode()
    m = STATED.search(text)
    assert m is not None, text[:600]
    stated = {"tomography_nm": float(m.group(1)), "noise_nm": float(m.group(2))}
    path = Path(tmp_path_factory.mktemp("tiptop")) / "three.ini"
    path.write_text(_to_k_band(text))
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        assert main(["tiptop", str(path), "--json"]) == 0
    answer = json.loads(out.getvalue())
    assert answer["source"].endswith("(run as it is)")
    return stated, SimpleNamespace(**answer)


def test_noise_stays_what_tomoscope_stated_at_k(run) -> None:  # type: ignore[no-untyped-def]
    stated, budget = run
    assert budget.science_wavelength_m == pytest.approx(2.2e-6)
    assert budget.noise_nm == pytest.approx(stated["noise_nm"], rel=0.05)
    # the tomography too: the science wavelength does not change the reconstructor's noise
    assert budget.tomography_nm == pytest.approx(stated["tomography_nm"], rel=0.2)


def test_full_budget(run) -> None:  # type: ignore[no-untyped-def]
    """TipTop's terms add up to its residual, and its Strehl at K is that residual's."""
    _, b = run
    assert min(b.fitting_nm, b.aliasing_nm, b.servo_lag_nm, b.tomography_nm) > 0
    assert b.spatio_temporal_nm**2 == pytest.approx(b.tomography_nm**2 + b.servo_lag_nm**2,
                                                    rel=1e-6)
    parts = b.fitting_nm**2 + b.aliasing_nm**2 + b.spatio_temporal_nm**2 + b.noise_nm**2
    assert parts <= b.total_nm**2 * (1 + 1e-9)
    assert b.total_nm**2 < 1.2 * parts  # the small terms TipTop adds stay small here
    assert b.strehl_psf is not None and 0 < b.strehl_psf < 1
    assert abs(b.strehl_psf - b.strehl_marechal) < 0.1
