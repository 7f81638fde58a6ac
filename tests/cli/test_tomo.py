"""The ``tomoscope tomo`` request contract (docs/api.md): JSON in, JSON out, exit 2 on bad input."""

import json
import subprocess
import sys

import numpy as np
import pytest

from tomoscope.atmosphere.profile import cn2dh_from_fractions, r0_from_cn2dh, theta0_arcsec
from tomoscope.fourier import SystemConfig, tomographic_error

PROFILE = {"heights_m": [0.0, 4000.0, 12000.0], "cn2dh": [2.0e-13, 0.6e-13, 0.4e-13]}


def run(payload, *args):
    text = payload if isinstance(payload, str) else json.dumps(payload)
    return subprocess.run(
        [sys.executable, "-m", "tomoscope.cli.main", "tomo", *args],
        input=text, capture_output=True, text=True, timeout=300,
    )


def test_single_request_answers_the_engine_and_the_parameters():
    system = {"asterism_diameter_arcmin": 2.0, "noise_rad2": 0.5, "n_lgs": 4}
    out = run({"profile": PROFILE, "system": system})
    assert out.returncode == 0, out.stderr
    ans = json.loads(out.stdout)
    h, j = np.array(PROFILE["heights_m"]), np.array(PROFILE["cn2dh"])
    ref = tomographic_error(h, j, SystemConfig.from_dict(system))
    assert np.isclose(ans["tomo_nm"], ref.total_nm[0], rtol=1e-12)
    assert ans["total_nm"] == ans["tomo_nm"]
    assert np.isclose(ans["tomography_nm"], ref.tomography_nm[0], rtol=1e-12)
    assert np.isclose(ans["noise_nm"], ref.noise_nm[0], rtol=1e-12)
    assert np.isclose(ans["r0_m"], r0_from_cn2dh(j), rtol=1e-12)
    assert np.isclose(ans["theta0_arcsec"], theta0_arcsec(j, h), rtol=1e-12)
    assert ans["system"]["n_lgs"] == 4


def test_batch_and_fractions_form(tmp_path):
    req = [
        {"profile": PROFILE},
        {"profile": {"heights_m": [0.0, 10000.0], "fractions": [3, 1], "r0_m": 0.12}},
    ]
    f = tmp_path / "req.json"
    f.write_text(json.dumps(req))
    out = run("", str(f))
    assert out.returncode == 0, out.stderr
    ans = json.loads(out.stdout)
    assert isinstance(ans, list) and len(ans) == 2
    assert np.isclose(ans[1]["r0_m"], 0.12, rtol=1e-12)
    j = cn2dh_from_fractions(np.array([3.0, 1.0]), 0.12)
    direct = tomographic_error(np.array([0.0, 10000.0]), j, SystemConfig())
    assert np.isclose(ans[1]["tomo_nm"], direct.total_nm[0], rtol=1e-12)


@pytest.mark.parametrize(
    ("payload", "field"),
    [
        ({"system": {}}, "profile"),
        ({"profile": PROFILE, "extra": 1}, "extra"),
        ({"profile": {**PROFILE, "wind": [1, 2, 3]}}, "profile.wind"),
        ({"profile": {"heights_m": [0, 1000]}}, "profile.cn2dh"),
        ('{"profile": {"heights_m": [0, 1000], "cn2dh": [1e-13, NaN]}}', "profile.cn2dh[1]"),
        ({"profile": {"heights_m": [0, 1000], "cn2dh": [1e-13, -1e-14]}}, "profile.cn2dh"),
        ({"profile": {"heights_m": [0, 1000, 2000], "cn2dh": [1e-13, 1e-14]}}, "profile.cn2dh"),
        ({"profile": {"heights_m": [1000, 0], "cn2dh": [1e-13, 1e-14]}}, "profile.heights_m"),
        ({"profile": {"heights_m": [0, 0], "cn2dh": [1e-13, 1e-14]}}, "profile.heights_m"),
        ({"profile": {"heights_m": [0, 1000], "cn2dh": [0, 0]}}, "profile.cn2dh"),
        ({"profile": {"heights_m": [0, 1000], "cn2dh": ["a", 0]}}, "profile.cn2dh[0]"),
        ({"profile": {"heights_m": [0], "fractions": [1]}}, "profile.r0_m"),
        ({"profile": PROFILE, "system": {"asterism_diameter_arcmin": 30}},
         "system.asterism_diameter_arcmin"),
        ({"profile": PROFILE, "system": {"n_lgs": 0}}, "system.n_lgs"),
        ({"profile": PROFILE, "system": {"n_lgs": 2.5}}, "system.n_lgs"),
        ({"profile": PROFILE, "system": {"colour": "red"}}, "system.colour"),
        ({"profile": PROFILE, "system": {"noise_rad2": -1}}, "system.noise_rad2"),
        ([{"profile": PROFILE}, {"profile": {"heights_m": [0], "cn2dh": [-1]}}],
         "[1].profile.cn2dh"),
        ("{not json", "request"),
    ],
)
def test_bad_input_exits_2_naming_the_field(payload, field):
    out = run(payload)
    assert out.returncode == 2, (out.stdout, out.stderr)
    assert field in out.stderr
    assert "Traceback" not in out.stderr
    assert out.stdout == ""


def test_missing_file_is_a_clean_error(tmp_path):
    out = run("", str(tmp_path / "nope.json"))
    assert out.returncode == 2 and "nope.json" in out.stderr and "Traceback" not in out.stderr


def test_long_list_is_batched_in_order_and_max_requests_sets_a_limit():
    """The command has no count limit of its own (the web API's is 100): a long list runs,
    in order; ``--max-requests`` sets one."""
    reqs = [{"profile": {"heights_m": PROFILE["heights_m"],
                         "cn2dh": [2e-13 * (1 + i / 200), 0.6e-13, 0.4e-13]}}
            for i in range(150)]
    refused = run(reqs, "--max-requests", "100")
    assert refused.returncode == 2
    assert "150 requests, more than the limit of 100" in refused.stderr
    assert "--max-requests" in refused.stderr
    done = run(reqs)
    assert done.returncode == 0, done.stderr
    answers = json.loads(done.stdout)
    h = np.array(PROFILE["heights_m"])
    j = np.array([r["profile"]["cn2dh"] for r in reqs])
    engine = tomographic_error(h, j, SystemConfig()).total_nm[:, 0]
    np.testing.assert_allclose([a["tomo_nm"] for a in answers], engine, rtol=1e-12)


def test_asterisms_answer_each_request_at_each_diameter():
    out = run([{"profile": PROFILE}, {"profile": PROFILE, "system": {"n_lgs": 3}}],
              "--asterisms", "1", "3")
    assert out.returncode == 0, out.stderr
    ans = json.loads(out.stdout)
    assert [(a["system"]["n_lgs"], a["asterism_diameter_arcmin"]) for a in ans] == [
        (6, 1.0), (6, 3.0), (3, 1.0), (3, 3.0)]
    h, j = np.array(PROFILE["heights_m"]), np.array(PROFILE["cn2dh"])
    ref = tomographic_error(h, j, SystemConfig(n_lgs=3), [1.0, 3.0]).total_nm
    np.testing.assert_allclose([a["total_nm"] for a in ans[2:]], ref, rtol=1e-12)
    refused = run({"profile": PROFILE}, "--system", '{"n_lgs": 4}')
    assert refused.returncode == 2 and "--system" in refused.stderr


@pytest.mark.parametrize("option", ["--max-requests", "--max-seconds", "--max-memory"])
def test_limit_options_refuse_nonsense(option):
    done = run([{"profile": PROFILE}], option, "0")
    assert done.returncode == 2
    assert option in done.stderr
