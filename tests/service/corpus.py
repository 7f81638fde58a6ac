"""Hostile and careless inputs, with the answer each must get.

Each case is a body (a JSON-able object, or raw bytes sent as they are) and what must come
back: ``None`` for an answer, or the ``loc`` of the refused field (without the leading
``"body"``). The same bodies go to ``tomoscope tomo`` and to ``POST /api/v1/tomography``.
"""

from __future__ import annotations

import json
from typing import Any

P3 = {"heights_m": [0.0, 4000.0, 12000.0], "cn2dh": [2e-13, 6e-14, 4e-14]}
GRID100 = [250.0 * i for i in range(100)]


def raw(text: str) -> bytes:
    return text.encode("utf-8")


def with_system(**system: Any) -> dict[str, Any]:
    return {"profile": P3, "system": system}


def two(h: float, j: float = 1e-13, **system: Any) -> dict[str, Any]:
    return {"profile": {"heights_m": [0.0, h], "cn2dh": [2e-13, j]}, "system": system}


Loc = tuple[Any, ...] | None

# (name, body, expected loc or None)
TOMOGRAPHY: list[tuple[str, Any, Loc]] = [
    ("ordinary", {"profile": P3}, None),
    ("ordinary 100 layers 4'", {"profile": {"heights_m": GRID100, "cn2dh": [3e-15] * 100},
                                "system": {"asterism_diameter_arcmin": 4.0}}, None),
    ("fractions form", {"profile": {"heights_m": [0, 10000], "fractions": [3, 1],
                                    "r0_m": 0.12}}, None),
    ("NGS, odd K", with_system(lgs_altitude_m=None, n_lgs=3, asterism_diameter_arcmin=1.0), None),
    ("layer above the LGS (documented, warned)", two(120_000.0), None),
    # the work bounds
    ("pitch 1e-6 m", with_system(dm_pitch_m=1e-6), ("system", "dm_pitch_m")),
    ("pitch 1e-4 m (its real cost fits: answered)", with_system(dm_pitch_m=1e-4), None),
    ("layer 1 cm under the LGS", two(89_999.99), ("profile", "heights_m", 1)),
    ("LGS 1 mm over a layer", {"profile": P3, "system": {"lgs_altitude_m": 12_000.001}},
     ("profile", "heights_m", 2)),
    ("NGS 10', 1000 layers to 10 000 km",
     {"profile": {"heights_m": [10_000.0 * i for i in range(1000)], "cn2dh": [1e-15] * 1000},
      "system": {"lgs_altitude_m": None, "asterism_diameter_arcmin": 10.0}},
     ("profile", "heights_m", 101)),
    ("NGS 10', 1000 layers to 999 km",
     {"profile": {"heights_m": [999.0 * i for i in range(1000)], "cn2dh": [1e-15] * 1000},
      "system": {"lgs_altitude_m": None, "asterism_diameter_arcmin": 10.0}},
     ("system", "asterism_diameter_arcmin")),  # a narrower asterism alone would fit
    ("24 guide stars at 10' (one profile: answered)",
     with_system(n_lgs=24, asterism_diameter_arcmin=10.0), None),
    # non-finite and overflowing numbers
    ("NaN", raw('{"profile": {"heights_m": [0, 1000], "cn2dh": [1e-13, NaN]}}'),
     ("profile", "cn2dh", 1)),
    ("Infinity", raw('{"profile": {"heights_m": [0, Infinity], "cn2dh": [1e-13, 1e-13]}}'),
     ("profile", "heights_m", 1)),
    ("1e309", raw('{"profile": {"heights_m": [0, 1000], "cn2dh": [1e-13, 1e309]}}'),
     ("profile", "cn2dh", 1)),
    ("-1e309 system", raw('{"profile": {"heights_m": [0], "cn2dh": [1e-13]}, '
                          '"system": {"noise_rad2": -1e309}}'), ("system", "noise_rad2")),
    ("cn2dh 1e300", two(1000.0, 1e300), ("profile", "cn2dh", 1)),
    ("outer scale 1e300", with_system(outer_scale_m=1e300), ("system", "outer_scale_m")),
    ("wavelength 1e-300", with_system(wavelength_m=1e-300), ("system", "wavelength_m")),
    ("wavelength 1e300", with_system(wavelength_m=1e300), ("system", "wavelength_m")),
    ("noise wavelength 0", with_system(noise_wavelength_m=0), ("system", "noise_wavelength_m")),
    ("r0 1e-300", {"profile": {"heights_m": [0], "fractions": [1], "r0_m": 1e-300}},
     ("profile", "r0_m")),
    ("fractions 1e308 overflow the sum",
     {"profile": {"heights_m": [0, 1], "fractions": [1e308, 1e308], "r0_m": 0.1}},
     ("profile", "fractions", 0)),
    # types
    ("n_lgs as a string", with_system(n_lgs="6"), ("system", "n_lgs")),
    ("n_lgs as a boolean", with_system(n_lgs=True), ("system", "n_lgs")),
    ("n_lgs 2.5", with_system(n_lgs=2.5), ("system", "n_lgs")),
    ("n_lgs 4.0, an integral float (numpy-based clients)", with_system(n_lgs=4.0), None),
    ("diameter as a string", with_system(telescope_diameter_m="39"),
     ("system", "telescope_diameter_m")),
    ("cn2dh booleans", {"profile": {"heights_m": [0, 1], "cn2dh": [True, False]}},
     ("profile", "cn2dh", 0)),
    ("heights a string", {"profile": {"heights_m": "high", "cn2dh": [1e-13]}},
     ("profile", "heights_m")),
    ("profile a list", {"profile": [1, 2]}, ("profile",)),
    ("system null", {"profile": P3, "system": None}, None),
    ("lone surrogate in a value", with_system(n_lgs="\ud800"), ("system", "n_lgs")),
    ("lone surrogate in a list", {"profile": {"heights_m": [0], "cn2dh": ["\udfff"]}},
     ("profile", "cn2dh", 0)),
    ("lone surrogate in a key", {"profile": P3, "\ud800": 1}, ("\\ud800",)),
    ("unknown system field", with_system(pupil=3), ("system", "pupil")),
    # ranges and consistency
    ("D 150 m", with_system(telescope_diameter_m=150.0), ("system", "telescope_diameter_m")),
    ("zenith 89", with_system(zenith_deg=89.0), ("system", "zenith_deg")),
    ("subaperture over D", with_system(telescope_diameter_m=8.0, subaperture_m=10.0),
     ("system", "subaperture_m")),
    ("asterism 30'", with_system(asterism_diameter_arcmin=30), ("system",
                                                                 "asterism_diameter_arcmin")),
    ("n_lgs 0", with_system(n_lgs=0), ("system", "n_lgs")),
    ("1500 layers", {"profile": {"heights_m": [10.0 * i for i in range(1500)],
                                 "cn2dh": [1e-15] * 1500}}, ("profile", "heights_m")),
    ("unsorted altitudes", {"profile": {"heights_m": [1000, 0], "cn2dh": [1e-13, 1e-13]}},
     ("profile", "heights_m", 1)),
    ("zero turbulence", {"profile": {"heights_m": [0, 1000], "cn2dh": [0, 0]}},
     ("profile", "cn2dh")),
    ("lengths differ", {"profile": {"heights_m": [0, 1000, 2000], "cn2dh": [1e-13, 1e-13]}},
     ("profile", "cn2dh")),
    ("cn2dh and fractions", {"profile": {**P3, "fractions": [1, 1, 1]}}, ("profile", "fractions")),
    ("no cn2dh", {"profile": {"heights_m": [0, 1]}}, ("profile", "cn2dh")),
    ("no profile", {"system": {}}, ("profile",)),
    # lists
    ("list", [{"profile": P3}, {"profile": P3, "system": {"n_lgs": 4}}], None),
    ("list, bad third item", [{"profile": P3}, {"profile": P3},
                              {"profile": {"heights_m": [0], "cn2dh": [-1]}}],
     (2, "profile", "cn2dh", 0)),
    ("list, bad n_lgs", [{"profile": P3, "system": {"n_lgs": "6"}}], (0, "system", "n_lgs")),
    ("empty list", [], ()),
    ("list of 101", [{"profile": P3}] * 101, ()),
    # not a request
    ("nested 100 000 deep", raw("[" * 100_000 + "]" * 100_000), ()),
    ("nested objects", raw('{"a":' * 50_000 + "1" + "}" * 50_000), ()),
    ("latin-1 bytes", '{"profile": {"heights_m": [0], "cn2dh": [1e-13]}, "é": 1}'.encode(
        "latin-1"), ()),
    ("not JSON", raw("{not json"), ()),
    ("a number", raw("3"), ()),
    ("a string", raw('"profile"'), ()),
    ("null", raw("null"), ()),
    ("empty", b"", ()),
    ("truncated", raw(json.dumps({"profile": P3})[:-3]), ()),
]


def encode(body: Any) -> bytes:
    """The bytes sent for a case (objects as JSON; lone surrogates kept as escapes)."""
    if isinstance(body, bytes):
        return body
    return json.dumps(body).encode("utf-8")
