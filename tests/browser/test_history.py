"""History and the live what-if's state in Chromium against a real server: Back and Forward
walk through a selection, a tab, a slider drag and a system; the what-if comes back from the
address on a reload; its selected × lies above the WebGL points; the percentile track has its
title, progress and cancel, and draws the database's p10, median and p90."""

from __future__ import annotations

import io
import re
from urllib.parse import unquote

import numpy as np
import pytest
from browser_helpers import READY, get_json, post_json
from PIL import Image

pytestmark = pytest.mark.browser

SELECTED = np.array([0xE4, 0x57, 0x2E])


def state(page) -> dict:  # noqa: ANN001
    """What the screen shows, as the page says it on its body and in its address."""
    return page.evaluate("""() => ({hash: location.hash, view: document.body.dataset.view,
        selected: document.body.dataset.selected || null,
        system: document.body.dataset.systemKey,
        tab: document.querySelector('.tabs a[aria-current=page]').dataset.view})""")


def settled(page, want_hash: str) -> dict:  # noqa: ANN001
    page.wait_for_function("h => location.hash === h && document.body.dataset.busy === 'false'",
                           arg=want_hash, timeout=180_000)
    page.wait_for_timeout(100)
    return state(page)


def hash_field(h: str, key: str) -> str | None:
    m = re.search(rf"(?:^#|&){re.escape(key)}=([^&]*)", h)
    return None if m is None else unquote(m.group(1))


def drag(page, field: str, values: list[float]) -> None:  # noqa: ANN001
    """A slider dragged through ``values`` (input events) and released (change)."""
    page.evaluate("""([id, values]) => { const s = document.querySelector('#wi-' + id);
        for (const v of values) { s.value = String(v); s.dispatchEvent(new Event('input')); }
        s.dispatchEvent(new Event('change')); }""", [field, values])


@pytest.mark.parametrize("size", [{"width": 1280, "height": 800}, {"width": 1600, "height": 1000}],
                         ids=["1280", "1600"])
def test_back_and_forward_walk_through_selection_tab_drag_and_system(page, table, size) -> None:  # noqa: ANN001
    page.set_viewport_size(size)
    page.goto(page.base + "/")
    page.wait_for_selector(READY, state="attached")
    start = settled(page, page.evaluate("location.hash"))
    assert start["selected"] is None and start["view"] == "distributions"
    # 1. a selection from the picker
    page.wait_for_selector("#pick-results li button")
    pid = page.locator("#pick-results li").first.get_attribute("data-id")
    page.locator("#pick-results li button").first.click()
    page.wait_for_selector(f"body[data-selected='{pid}']", state="attached")
    selected = settled(page, page.evaluate("location.hash"))
    # 2. a tab
    page.locator(".tabs a[data-view='cumulative']").click()
    page.wait_for_selector("body[data-view='cumulative']", state="attached")
    tab = settled(page, page.evaluate("location.hash"))
    assert tab["tab"] == "cumulative" and tab["selected"] == pid
    page.locator(".tabs a[data-view='distributions']").click()
    page.wait_for_selector("body[data-view='distributions']", state="attached")
    back_on_first = settled(page, page.evaluate("location.hash"))
    # 3. a drag of the Θ slider through four positions: one entry, Back undoes it whole
    drag(page, "asterism_arcmin", [1.3, 2.1, 2.7, 3.1])
    page.wait_for_selector("#whatif-card[data-kind='database']", state="attached",
                           timeout=180_000)
    dragged = settled(page, page.evaluate("location.hash"))
    assert hash_field(dragged["hash"], "wi.asterism_arcmin") == "3.1"
    # 4. a system: the what-if shown in every plot (a job computes it)
    page.locator("#wi-apply").click()
    page.wait_for_selector("#histograms .card[data-asterism='3.1']", state="attached",
                           timeout=180_000)
    system = settled(page, page.evaluate("location.hash"))
    assert system["system"] != dragged["system"]
    assert hash_field(system["hash"], "asterisms_arcmin") == "3.1"

    walk = [start, selected, tab, back_on_first, dragged, system]
    # each step an address of its own
    assert all(a["hash"] != b["hash"] for a, b in zip(walk, walk[1:], strict=False))
    jobs: list[str] = []
    page.on("request", lambda r: r.url.endswith("/api/v1/jobs") and jobs.append(r.url))
    # Back, step by step, to the first state: each shows what it showed then
    for want in reversed(walk[:-1]):
        page.go_back()
        got = settled(page, want["hash"])
        assert got == want
    assert page.locator("#whatif-card").is_hidden()  # no what-if in the first state
    assert page.locator("#histograms .card").count() == len(table["asterisms_arcmin"])
    # and Forward again to the system
    for want in walk[1:]:
        page.go_forward()
        got = settled(page, want["hash"])
        assert got == want
    assert page.locator("#histograms .card").count() == 1
    assert jobs == []  # every system came back from the page's cache: nothing recomputed
    assert page.console.errors == []


def test_the_what_if_comes_back_from_the_address_on_a_reload(page, table) -> None:  # noqa: ANN001
    pid = table["ids"][7]
    page.goto(page.base + f"/#profile={pid}")
    page.wait_for_selector(f"body[data-selected='{pid}']", state="attached")
    drag(page, "noise_rad2", [2.0, 2.5])
    drag(page, "asterism_arcmin", [2.9, 3.3])
    page.wait_for_selector("#whatif-card[data-kind='database']", state="attached",
                           timeout=180_000)
    before = page.evaluate("location.hash")
    assert hash_field(before, "wi.noise_rad2") == "2.5"
    assert hash_field(before, "wi.asterism_arcmin") == "3.3"
    label = page.locator("#whatif-label").inner_text()
    status = page.locator("#whatif-status").inner_text()
    page.reload()
    page.wait_for_selector(READY, state="attached")
    page.wait_for_selector("#whatif-card[data-kind='database']", state="attached",
                           timeout=180_000)
    assert page.evaluate("location.hash") == before
    assert page.locator("#wi-noise_rad2").input_value() == "2.5"
    assert page.locator("#wi-asterism_arcmin").input_value() == "3.3"
    assert page.locator("#wi-asterism_arcmin-value").inner_text() == "3.3′"
    assert page.locator("#whatif-label").inner_text() == label
    assert page.locator("#whatif-status").inner_text() == status  # the same exact percentile
    # the plots carry their titles
    titles = [page.locator(f"#{d}").evaluate("d => d.layout.title.text")
              for d in ("wi-plot-hist", "wi-plot-density")]
    assert all("Θ = 3.3′" in t for t in titles), titles
    assert page.console.errors == []


def test_the_selected_cross_is_drawn_above_the_points(page, table) -> None:  # noqa: ANN001
    pid = table["ids"][11]
    page.goto(page.base + f"/#profile={pid}")
    page.wait_for_selector(f"body[data-selected='{pid}']", state="attached")
    drag(page, "asterism_arcmin", [2.4])
    page.wait_for_selector("#whatif-card[data-kind='database']", state="attached",
                           timeout=180_000)
    page.wait_for_timeout(500)
    div = page.locator("#wi-plot-density")
    info = div.evaluate("""d => {
        const i = d.data.findIndex(t => (t.name || '').startsWith('selected'));
        const fl = d._fullLayout, t = d.data[i];
        const gl = d.querySelector('.gl-container'), svg = d.querySelector('.main-svg');
        return {i, types: d.data.map(t => t.type), glUnder: d.classList.contains('gl-under'),
          zGl: gl ? Number(getComputedStyle(gl).zIndex) : null,
          zSvg: Number(getComputedStyle(svg).zIndex),
          px: fl.xaxis._offset + fl.xaxis.l2p(t.x[0]), py: fl.yaxis._offset + fl.yaxis.l2p(t.y[0]),
          inSvg: svg.querySelectorAll('.scatterlayer .trace').length}; }""")
    assert info["i"] > 0 and info["types"][info["i"]] == "scatter"  # after the points, as SVG
    if info["types"][0] == "scattergl":
        # plotly puts its WebGL canvas above the SVG; the page stacks it below
        assert info["glUnder"] and info["zGl"] < info["zSvg"]
    # on the pixels: the centre of the × is its own colour, not a point's blue over it
    img = np.asarray(Image.open(io.BytesIO(div.screenshot())).convert("RGB")).astype(int)
    x, y = round(info["px"]), round(info["py"])
    patch = img[y - 1:y + 2, x - 1:x + 2].reshape(-1, 3)
    assert np.min(np.abs(patch - SELECTED).sum(axis=1)) < 40, patch
    assert page.console.errors == []


def test_the_percentile_track_has_a_title_progress_and_cancel(page, table) -> None:  # noqa: ANN001
    pid = table["ids"][3]
    page.goto(page.base + f"/#profile={pid}")
    page.wait_for_selector(f"body[data-selected='{pid}']", state="attached")
    held = []
    page.route("**/whatif/track", lambda route: held.append(route))  # answered only later
    failed: list[str] = []
    page.on("requestfailed", lambda r: "/whatif/track" in r.url and failed.append(r.failure or ""))
    page.locator("#wi-track").click()
    page.wait_for_selector("#wi-track-cancel", state="visible")
    assert pid in page.locator("#wi-track-title").inner_text()
    assert page.locator("#wi-track-progress").is_visible()
    assert "computing" in page.locator("#wi-track-progress").inner_text()
    assert hash_field(page.evaluate("location.hash"), "track") == pid
    page.locator("#wi-track-cancel").click()
    page.wait_for_function("() => document.querySelector('#wi-track-section').hidden")
    for _ in range(50):
        if failed:
            break
        page.wait_for_timeout(100)
    assert failed, "the track's request was not stopped"
    assert hash_field(page.evaluate("location.hash"), "track") is None
    assert "cancelled" in page.locator("#wi-note").inner_text()
    page.unroute("**/whatif/track")
    # asked again, it is drawn: the profile's error and percentile beside the database's band
    page.locator("#wi-track").click()
    # drawn point by point: all 12 diameters
    page.wait_for_selector("#wi-plot-track[data-points='12']", state="attached", timeout=180_000)
    traces = page.locator("#wi-plot-track").evaluate(
        "d => Object.fromEntries(d.data.map(t => [t.name, {x: t.x, y: t.y}]))")
    x = traces["database median"]["x"]
    k = x.index(2.0)
    e2 = np.array(table["total_nm"]["2"])
    # the engine's quadrature tolerance: the track's evaluation and the table's agree to 1e-2
    for name, q in (("database p10", 0.1), ("database median", 0.5), ("database p10–p90", 0.9)):
        assert traces[name]["y"][k] == pytest.approx(float(np.quantile(e2, q)), rel=1e-2), name
    assert traces[f"{pid} error"]["y"][k] == pytest.approx(e2[table["ids"].index(pid)], rel=1e-2)
    assert pid in page.locator("#wi-track-title").inner_text()
    assert "whole database" in page.locator("#wi-track-note").inner_text()
    assert page.locator("#wi-track-cancel").is_hidden()
    assert page.locator("#wi-track-progress").is_hidden()
    assert page.console.errors == []


def test_a_linked_database_of_one_asterism_sets_the_slider_to_it(page, server) -> None:  # noqa: ANN001
    job = post_json(server + "/api/v1/jobs", {"database": "default", "asterisms_arcmin": [3.2]})
    for _ in range(600):
        if job["status"] in ("done", "failed", "cancelled"):
            break
        page.wait_for_timeout(200)
        job = get_json(server + f"/api/v1/jobs/{job['id']}")
    assert job["status"] == "done", job
    db = job["result_database"]
    page.goto(page.base + f"/#db={db}")
    page.wait_for_selector(READY, state="attached")
    page.wait_for_selector(f"body[data-database='{db}']", state="attached")
    assert page.locator("#wi-asterism_arcmin").input_value() == "3.2"
    assert page.locator("#wi-asterism_arcmin-value").inner_text() == "3.2′"
    listed = next(d for d in get_json(server + "/api/v1/databases") if d["id"] == db)
    assert "Θ 3.2′" in listed["name"]
    assert page.console.errors == []
