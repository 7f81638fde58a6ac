"""Accuracy of the fast engine against a converged reference (docs/engine.md#convergence-study).

The reference is the general path (direct χ, complex solve) integrated by the midpoint rule on
uniform grids of the whole controlled square, independent of the polar rule, the χ table and the
kernels, refined from 512² by doubling until it stops moving (a change under REF_SETTLED, or
2048²). Its own error is bounded by its last change (the midpoint rule converges as h², so the
finest value is within a third of that change once asymptotic); the test charges that whole
change to the engine: |fast/ref_2n − 1| + |ref_2n/ref_n − 1| ≤ 0.5 %.
Cases: ESO 35-layer profiles, generated database profiles (100 bins of 250 m), and profiles of
two to six discrete thin layers, where R(f) is sharply peaked.
"""

import numpy as np
import pytest

from tomoscope.atmosphere.generator import generate_paranal
from tomoscope.atmosphere.reference import reference_profile
from tomoscope.fourier import SystemConfig, tomographic_error
from tomoscope.fourier.reference import reference_error

pytestmark = pytest.mark.slow

J0 = 3.3e-13
TOL = 5e-3


def _cases():
    out = []
    for name in ("eso35-median", "eso35-q4"):
        p = reference_profile(name)
        out.append((name, p.heights_m, p.cn2dh))
    gen = generate_paranal(n_nights=3, profiles_per_night=40, seed=7)
    rng = np.random.default_rng(3)
    for i in rng.choice(len(gen), 3, replace=False):
        out.append((f"generated-{gen.ids[i]}", gen.heights_m, gen.cn2dh[i]))
    thin = {
        "ground+12km": ([0.0, 12000.0], [0.6, 0.4]),
        "close pair": ([10000.0, 10250.0], [0.5, 0.5]),
        "three": ([0.0, 6000.0, 14000.0], [0.5, 0.3, 0.2]),
        "six equal": ([0.0, 2000.0, 5000.0, 9000.0, 13000.0, 18000.0], [1 / 6] * 6),
        "five high": ([0.0, 11000.0, 13000.0, 15000.0, 20000.0], [0.3, 0.2, 0.2, 0.2, 0.1]),
    }
    for name, (h, w) in thin.items():
        out.append((name, np.array(h), J0 * np.array(w)))
    return out


CASES = _cases()

REF_SETTLED = 2e-3
"""A reference change from n² to (2n)² below this ends the refinement. Six equal layers with
NGS at 4′ need 2048²: R(f) has peaks narrower than the 1024² step there (512² → 1024² moves the
reference by 0.46 %, 1024² → 2048² by 0.05 %)."""
SYSTEMS = {"lgs": SystemConfig(), "ngs": SystemConfig(lgs_altitude_m=None, noise_rad2=0.3)}


def settled_reference(h, j, s, asterism, value=None):  # noqa: ANN001, ANN201
    """The uniform-grid reference (nm), from 512² doubled until it changes by less than
    REF_SETTLED or reaches 2048²: (finest, the one before, their relative change, finest n).

    Given the ``value`` under test, a reference whose own change is what leaves the tolerance
    undecided (``|value/ref - 1| + change > TOL``) is doubled once more, to 4096² (some 9 s for
    one profile): the check then stands on a settled reference, never on a looser tolerance."""
    to_nm = s.wavelength_m * 1e9 / (2 * np.pi)
    n = 512
    coarse = np.sqrt(reference_error(h, j, s, asterism, n)["total"]) * to_nm
    while True:
        n *= 2
        ref = np.sqrt(reference_error(h, j, s, asterism, n)["total"]) * to_nm
        change = abs(ref / coarse - 1)
        if change < REF_SETTLED or n >= 2048:
            break
        coarse = ref
    if value is not None and n == 2048 and abs(value / ref - 1) + change > TOL:
        coarse, n = ref, 4096
        ref = np.sqrt(reference_error(h, j, s, asterism, n)["total"]) * to_nm
        change = abs(ref / coarse - 1)
    return ref, coarse, change, n


@pytest.mark.parametrize("system", list(SYSTEMS))
@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
@pytest.mark.parametrize("asterism", [1.0, 4.0])
def test_fast_engine_within_half_a_percent_of_the_converged_reference(case, system, asterism):
    name, h, j = case
    s = SYSTEMS[system]
    if system == "ngs" and not name.startswith(("eso35-median", "generated", "six")):
        pytest.skip("NGS checked on a subset to bound the run time")
    fast = tomographic_error(h, j, s, [asterism])
    ref, coarse, ref_uncertainty, n = settled_reference(h, j, s, asterism, fast.total_nm[0])
    err = abs(fast.total_nm[0] / ref - 1)
    assert err + ref_uncertainty <= TOL, (name, fast.total_nm[0], ref, coarse, n)
    # the engine's own estimate bounds its error (it is meant to be conservative), up to the
    # reference's own uncertainty, which is part of the error measured here
    assert fast.rel_error_estimate[0] + 1e-4 + ref_uncertainty >= err or err < 1e-3, (
        name,
        fast.rel_error_estimate[0],
        err,
        ref_uncertainty,
    )


WIDE_CASES = [
    # (guide stars, LGS altitude or None, asterism ′): where engines 2.1-2.2 accepted level 2
    # with errors of 1-4 % (wide asterisms: R oscillates in angle in the octave below the four
    # outer ones) or 0.66 % (five stars at 2′), their two first levels agreeing
    (3, 90e3, 4.0),
    (3, 90e3, 6.0),
    (4, 90e3, 6.0),
    (3, None, 6.0),
    (6, 90e3, 6.0),
    (5, 90e3, 2.0),
    (3, 90e3, 9.0),
]


@pytest.mark.parametrize("n_lgs, lgs, asterism", WIDE_CASES)
def test_other_systems_and_wide_asterisms_within_half_a_percent(n_lgs, lgs, asterism):
    # default-database profiles from three nights, checked against the uniform-grid reference
    gen = generate_paranal()
    rows = [40, 4000, 8000]
    s = SystemConfig(n_lgs=n_lgs, lgs_altitude_m=lgs)
    fast = tomographic_error(gen.heights_m, gen.cn2dh[rows], s, [asterism])
    for q, row in enumerate(rows):
        # wide asterisms need the finer grids (0.4-0.7 % from 512² to 1024² at 6-9′)
        ref, coarse, ref_uncertainty, n = settled_reference(gen.heights_m, gen.cn2dh[row], s,
                                                            asterism, fast.total_nm[q, 0])
        err = abs(fast.total_nm[q, 0] / ref - 1)
        assert err + ref_uncertainty <= TOL, (row, fast.total_nm[q, 0], ref, coarse, n)
