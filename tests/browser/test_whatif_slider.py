"""The live what-if in Chromium against a real server: the sample while a slider moves, the
whole database when it is released, superseded and cancelled jobs, the percentile track."""

from __future__ import annotations

import numpy as np
import pytest
from browser_helpers import READY, get_json, screenshot

from tomoscope.analysis.distribution import percentile_of

pytestmark = pytest.mark.browser

MOVE = """(v) => { const s = document.querySelector('#wi-asterism_arcmin'); s.value = String(v);
    s.dispatchEvent(new Event('input')); }"""
RELEASE = """() => document.querySelector('#wi-asterism_arcmin')
    .dispatchEvent(new Event('change'))"""


def open_with_profile(page, pid: str) -> None:  # noqa: ANN001
    page.goto(page.base + f"/#profile={pid}")
    page.wait_for_selector(READY, state="attached")
    page.wait_for_selector(f"body[data-selected='{pid}']", state="attached")


def test_slider_sample_while_moving_and_the_whole_database_on_release(page, table) -> None:  # noqa: ANN001
    pid = table["ids"][5]
    open_with_profile(page, pid)
    n = len(table["ids"])
    # the what-if's plots are drawn ahead, out of sight, and the card hidden again
    page.wait_for_function("() => !!document.querySelector('#wi-plot-density').data")
    page.wait_for_function("() => !document.querySelector('#whatif-card')"
                           ".classList.contains('wi-prewarm')")
    assert page.locator("#whatif-card").is_hidden()
    seq0 = int(page.evaluate("document.querySelector('#whatif-card').dataset.sampleSeq || 0"))
    for v in (1.2, 1.9, 2.6, 3.3):
        page.evaluate(MOVE, v)
    # the latest position is answered by the sample, labelled as such
    page.wait_for_function(
        "(s) => Number(document.querySelector('#whatif-card').dataset.sampleSeq || 0) > s",
        arg=seq0)
    page.wait_for_function("() => document.querySelector('#whatif-label').textContent"
                           ".includes('Θ = 3.3′')")
    assert page.locator("#whatif-card").get_attribute("data-kind") == "sample"
    label = page.locator("#whatif-label").inner_text()
    n_sample = 384  # the default sample; the test database may be smaller than it
    if n > n_sample:
        assert "stratified sample" in label and "estimate" in label
    else:
        assert "the sample is the whole database" in label
    status = page.locator("#whatif-status").inner_text()
    assert pid in status and "±" in status and "(sample)" in status
    hist = page.locator("#wi-plot-hist").evaluate("d => d.data[0].y.reduce((a, b) => a + b)")
    assert hist == pytest.approx(1.0)
    screenshot(page, "whatif-sample")
    # released: the whole database, exact
    page.evaluate(RELEASE)
    page.wait_for_selector("#whatif-card[data-kind='database']", state="attached",
                           timeout=180_000)
    assert "whole database" in page.locator("#whatif-label").inner_text()
    assert "computed" in page.locator("#whatif-label").inner_text()
    xs = page.locator("#wi-plot-density").evaluate("d => d.data[0].y")
    assert len(xs) == n
    # its percentile is that of the job's table, computed here independently
    dbs = [d for d in get_json(page.base + "/api/v1/databases") if d["source"] == "job"]
    got = None
    for d in dbs:
        t = get_json(page.base + f"/api/v1/databases/{d['id']}/table")
        if t["asterisms_arcmin"] == [3.3]:
            got = t
    assert got is not None
    e = np.array(got["total_nm"]["3.3"])
    want = float(percentile_of(np.sort(e), e[got["ids"].index(pid)]))
    status = page.locator("#whatif-status").inner_text()
    assert f"percentile {want:.1f} (whole database)" in status, status
    assert page.locator("#wi-cancel").is_hidden()
    screenshot(page, "whatif-database")
    assert page.console.errors == []


def test_a_newer_release_cancels_the_job_under_way_and_cancel_stops_it(page, table) -> None:  # noqa: ANN001
    open_with_profile(page, table["ids"][0])
    posted: list[str] = []
    noise: dict[str, float] = {}

    def on_response(r) -> None:  # noqa: ANN001
        if r.url.endswith("/api/v1/jobs") and r.request.method == "POST":
            body = r.json()
            posted.append(body["id"])
            noise[body["id"]] = body["system"]["noise_rad2"]

    page.on("response", on_response)
    deleted: list[str] = []
    page.on("request", lambda r: r.method == "DELETE" and deleted.append(r.url))
    # two releases in a row: the first job is superseded
    page.evaluate("""() => { const s = document.querySelector('#wi-noise_rad2'); s.value = '3.15';
        s.dispatchEvent(new Event('input')); s.dispatchEvent(new Event('change'));
        s.value = '3.4'; s.dispatchEvent(new Event('input'));
        s.dispatchEvent(new Event('change')); }""")
    page.wait_for_function("() => !document.querySelector('#wi-cancel').hidden "
                           "|| document.querySelector('#whatif-card').dataset.kind === 'database'")
    page.wait_for_selector("#whatif-card[data-kind='database']", state="attached",
                           timeout=180_000)
    page.wait_for_timeout(300)
    assert len(posted) >= 1
    assert "rad²" in page.locator("#whatif-label").inner_text()
    assert "3.4 rad²" in page.locator("#whatif-label").inner_text()
    if len(posted) == 2:
        superseded = next(j for j in posted if noise[j] == 3.15)
        assert any(superseded in u for u in deleted), (posted, deleted)
        first = get_json(page.base + f"/api/v1/jobs/{superseded}")
        assert first["status"] in ("cancelled", "done")  # done if it finished before the DELETE
    # the cancel button, pressed as soon as it shows, stops the job
    n_deleted = len(deleted)
    page.evaluate("""() => { const s = document.querySelector('#wi-outer_scale_m'); s.value = '61';
        s.dispatchEvent(new Event('input')); s.dispatchEvent(new Event('change'));
        const b = document.querySelector('#wi-cancel');
        if (b.hidden) throw new Error('no cancel button while the job runs');
        b.click(); }""")
    page.wait_for_function("() => document.querySelector('#wi-cancel').hidden")
    for _ in range(100):
        if len(deleted) > n_deleted:
            break
        page.wait_for_timeout(100)
    assert len(deleted) == n_deleted + 1
    jid = deleted[-1].rsplit("/", 1)[1]
    job = get_json(page.base + f"/api/v1/jobs/{jid}")
    assert job["system"]["outer_scale_m"] == 61.0  # the job the button stopped
    status = job["status"]
    for _ in range(100):
        if status in ("cancelled", "done"):
            break
        page.wait_for_timeout(100)
        status = get_json(page.base + f"/api/v1/jobs/{jid}")["status"]
    assert status in ("cancelled", "done")  # done only if it ended before the DELETE came
    page.wait_for_function("() => document.querySelector('#wi-note').textContent"
                           ".includes('cancelled')")
    assert page.console.errors == []


def test_percentile_track_of_the_selected_profile(page, table) -> None:  # noqa: ANN001
    pid = table["ids"][9]
    open_with_profile(page, pid)
    page.locator("#wi-track").click()
    # drawn point by point as the diameters come (smallest first), then whole
    page.wait_for_selector("#wi-plot-track[data-points]", state="attached", timeout=180_000)
    first = int(page.locator("#wi-plot-track").get_attribute("data-points"))
    page.wait_for_selector("#whatif-card[data-track='drawn']",
                           state="attached", timeout=180_000)
    page.wait_for_selector("#wi-plot-track[data-points='12']", state="attached")
    assert 1 <= first <= 12
    trace = page.locator("#wi-plot-track").evaluate(
        "d => { const t = d.data.find(t => (t.name || '').endsWith(' percentile'));"
        " return {x: t.x, y: t.y}; }")
    assert len(trace["x"]) == 12 and trace["x"][0] == 0.5 and trace["x"][-1] == 6.0
    assert all(0 <= y <= 100 for y in trace["y"])
    # the built diameters of the database, where the table gives the rank directly
    e2 = np.array(table["total_nm"]["2"])
    k = trace["x"].index(2.0) if 2.0 in trace["x"] else None
    if k is not None:
        want = float(percentile_of(np.sort(e2), e2[table["ids"].index(pid)]))
        assert abs(trace["y"][k] - want) <= 100 / e2.size + 1e-9
    assert "moves" in page.locator("#wi-track-note").inner_text()
    # no what-if yet: its distribution plots leave no empty space above the track
    assert page.locator("#wi-plots").is_hidden()
    screenshot(page, "whatif-track")
    assert page.console.errors == []
