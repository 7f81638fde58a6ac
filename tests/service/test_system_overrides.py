"""The system overrides of a request: given, left out, or null."""

from __future__ import annotations

import pytest

from tomoscope.fourier.system import SystemConfig
from tomoscope.service.errors import InvalidRequest
from tomoscope.service.models import SystemIn
from tomoscope.service.tomography import build_system

BASE = SystemConfig(n_lgs=3, dm_pitch_m=0.6, lgs_altitude_m=85e3)


def test_null_fields_take_the_base_value() -> None:
    # explicit nulls (what a JSON client sends for "no override") are not overrides
    overrides = SystemIn.model_validate({"dm_pitch_m": None, "n_lgs": None, "noise_rad2": 1.0})
    system = build_system(overrides, BASE)
    assert system.dm_pitch_m == 0.6
    assert system.n_lgs == 3
    assert system.noise_rad2 == 1.0


def test_null_lgs_altitude_means_natural_guide_stars() -> None:
    system = build_system(SystemIn.model_validate({"lgs_altitude_m": None}), BASE)
    assert system.lgs_altitude_m is None
    assert build_system(SystemIn.model_validate({}), BASE).lgs_altitude_m == 85e3


def test_pitch_larger_than_the_telescope_names_the_field() -> None:
    with pytest.raises(InvalidRequest) as info:
        build_system(SystemIn.model_validate({"telescope_diameter_m": 8.0, "dm_pitch_m": 10.0}))
    assert info.value.problems[0].loc == ("system", "dm_pitch_m")


def test_systems_made_once_per_overrides_stay_apart() -> None:
    # the items of a list share their systems: equal overrides give the one system, any other
    # override, base or location gives its own (and an error names its own location every time)
    a = build_system(SystemIn.model_validate({"noise_rad2": 1.0}), BASE)
    assert build_system(SystemIn.model_validate({"noise_rad2": 1.0}), BASE) is a
    b = build_system(SystemIn.model_validate({"noise_rad2": 2.0}), BASE)
    c = build_system(SystemIn.model_validate({"noise_rad2": 1.0}))
    assert (a.noise_rad2, b.noise_rad2, c.noise_rad2) == (1.0, 2.0, 1.0)
    assert (a.n_lgs, c.n_lgs) == (3, SystemConfig().n_lgs)
    bad = SystemIn.model_validate({"telescope_diameter_m": 8.0, "dm_pitch_m": 10.0})
    for loc in (("system",), (4, "system"), ("system",)):
        with pytest.raises(InvalidRequest) as info:
            build_system(bad, loc=loc)
        assert info.value.problems[0].loc == (*loc, "dm_pitch_m")
