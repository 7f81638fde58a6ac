"""Under ``CI=true`` a comparison with astro-p3 that cannot run fails the run instead of being
skipped: pytest is run on one P3 test with ``p3`` made unimportable, with and without CI."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUN = """
import sys
sys.modules["p3"] = None  # import p3... raises ImportError
import pytest
sys.exit(pytest.main(["-q", "-p", "no:cacheprovider", "-rA",
                      "tests/fourier/test_p3_agreement.py::test_harness_reproduces_a_closed_form_limit"]))
"""


def _run(ci: str | None) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    if ci is not None:
        env["CI"] = ci
    return subprocess.run([sys.executable, "-c", RUN], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=600)


def test_missing_p3_fails_under_ci() -> None:
    r = _run("true")
    assert r.returncode == 1, r.stdout[-2000:]
    assert "under CI=true the comparisons with P3 must run" in r.stdout
    assert " skipped" not in r.stdout.splitlines()[-1]


def test_missing_p3_is_a_skip_elsewhere() -> None:
    r = _run(None)
    assert r.returncode == 0, r.stdout[-2000:]
    assert "1 skipped" in r.stdout.splitlines()[-1]
