"""The dashboard's partial plotly.js holds every trace type the dashboard draws."""

from __future__ import annotations

import re
from pathlib import Path

import plotly.graph_objects as go
import pytest
from browser_helpers import READY, get_json
from plotly.basedatatypes import BaseTraceType
from plotly.offline import get_plotlyjs_version

pytestmark = pytest.mark.browser

FRONTEND = Path(__file__).resolve().parents[2] / "frontend"
BUILD_ENTRY = Path(__file__).resolve().parents[2] / "tools" / "plotly-bundle" / "entry.js"


def plotly_trace_types() -> set[str]:
    """Every trace type of plotly (the Python package's list, the same release)."""
    return {cls().type for name in dir(go)
            if isinstance(cls := getattr(go, name), type) and issubclass(cls, BaseTraceType)
            and cls is not BaseTraceType}


def used_trace_types() -> set[str]:
    """The trace types named in the dashboard's code: `type: "<a plotly trace type>"`."""
    known = plotly_trace_types()
    found = set()
    for js in (FRONTEND / "js").glob("*.js"):
        found |= {t for t in re.findall(r'type:\s*"(\w+)"', js.read_text("utf-8")) if t in known}
        # a trace type chosen at run time: `gl ? "scattergl" : "scatter"`
        found |= {t for t in re.findall(r'"(\w+)"', js.read_text("utf-8"))
                  if t in known and t.startswith("scatter")}
    return found


def test_the_bundle_registers_every_trace_type_the_dashboard_uses(page) -> None:  # noqa: ANN001
    used = used_trace_types()
    assert {"scatter", "bar"} <= used  # the scan finds the dashboard's traces
    health = get_json(page.base + "/api/v1/health")
    assert health["plotly_bundle"] == "partial"
    page.goto(page.base + "/")
    page.wait_for_selector(READY, state="attached")
    version = page.evaluate("Plotly.version")
    registered = set(page.evaluate("Object.keys(Plotly.PlotSchema.get().traces)"))
    assert version == get_plotlyjs_version() == health["plotly_version"]
    missing = used - registered
    assert not missing, f"trace types drawn but not in the bundle: {sorted(missing)} (add them "\
        f"to {BUILD_ENTRY.relative_to(BUILD_ENTRY.parents[2])} and rebuild)"
    assert len(registered) < len(plotly_trace_types()) / 4  # a partial bundle, not the full one
    assert not page.console.errors, page.console.errors
