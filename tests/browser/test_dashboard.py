"""The dashboard in Chromium against a real ``tomoscope serve``: loading, drawing, selecting,
links, the representative-profile picker and recomputing for another system."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from browser_helpers import READY, get_json, screenshot
from scipy import stats

pytestmark = pytest.mark.browser


def open_dashboard(page, fragment: str = "") -> None:  # noqa: ANN001
    page.goto(page.base + "/" + fragment)
    page.wait_for_selector(READY, state="attached")


def selected_id(page) -> str:  # noqa: ANN001
    return page.evaluate("document.body.dataset.selected || ''")


def hash_profile(page) -> str | None:  # noqa: ANN001
    m = re.search(r"(?:^#|&)profile=([^&]+)", page.evaluate("location.hash"))
    return None if m is None else page.evaluate("decodeURIComponent", m.group(1))


def wait_selected(page, profile_id: str | None = None) -> str:  # noqa: ANN001
    if profile_id is None:
        page.wait_for_selector("body[data-selected]", state="attached")
    else:
        page.wait_for_selector(f"body[data-selected='{profile_id}']", state="attached")
    return selected_id(page)


def profile_trace(page) -> dict:  # noqa: ANN001
    return page.evaluate(
        "(() => { const d = document.querySelector('#plot-profile').data[0];"
        " return {name: d.name, x: d.x, y: d.y}; })()"
    )


def test_page_loads_without_console_errors_and_every_plot_draws(page, table) -> None:  # noqa: ANN001
    open_dashboard(page)
    n = len(table["ids"])
    asterisms = table["asterisms_arcmin"]
    # one histogram per asterism, bars summing to every profile
    cards = page.locator("#histograms .card")
    assert cards.count() == len(asterisms)
    for k, a in enumerate(asterisms):
        card = cards.nth(k)
        assert float(card.get_attribute("data-asterism")) == pytest.approx(a)
        counts = card.locator(".plot").evaluate("d => d.data[0].y")
        assert sum(counts) == n
        assert card.locator(".plot .bars path").count() > 0  # bars were drawn, not just data
    # the density and percentile plots hold every profile, drawn on WebGL or SVG
    for sel in ("#plot-density", "#plot-percentiles"):
        assert page.locator(sel).evaluate("d => d.data[0].x.length") == n
        drawn = (page.locator(f"{sel} canvas").count()
                 + page.locator(f"{sel} .scatterlayer .point").count())
        assert drawn > 0
    # the 25/50/75 % contours are there, as line traces drawn after the points
    contours = page.locator("#plot-density").evaluate(
        "d => d.data.map((t, i) => [i, t.legendgroup || '', t.name || '',"
        " (t.x || []).filter(v => v !== null).length]).filter(t => t[1] === 'contours')")
    assert [c[2].split(" ")[0] for c in contours] == ["25", "50", "75"]
    assert all(c[0] > 0 and c[3] > 2 for c in contours)
    # comparison profiles: each named ESO 35-layer line sits at its error from the API
    comparisons = get_json(page.base + "/api/v1/databases/default/comparisons")
    eso = [c for c in comparisons if c["kind"] == "eso35"]
    assert eso, "the small database carries the ESO 35-layer comparison profiles"
    lines = page.locator("#histograms .plot").first.evaluate(
        "d => { const t = d.data.find(t => t.legendgroup === 'eso35');"
        " return {x: t.x, text: t.text}; }")
    for c in eso:
        want = next(e["total_nm"] for e in c["errors"] if e["asterism_arcmin"] == asterisms[0])
        i = lines["text"].index(c["name"])
        assert lines["x"][i] == pytest.approx(want, rel=1e-9)
    # the database median line is the median of the column
    med = page.locator("#histograms .plot").first.evaluate(
        "d => d.data.find(t => (t.name || '').startsWith('database median')).x[0]")
    assert med == pytest.approx(float(np.median(table["total_nm"][f"{asterisms[0]:g}"])), rel=1e-9)
    assert page.locator("#errors .error").count() == 0
    assert page.console.errors == [], page.console.errors
    screenshot(page, "distributions-laptop")


def test_large_screen_layout(browser, server) -> None:  # noqa: ANN001
    ctx = browser.new_context(viewport={"width": 2560, "height": 1440})
    # a new page outside the `page` fixture, at another width
    try:
        pg = ctx.new_page()
        errors: list[str] = []
        pg.on("console", lambda m: m.type == "error" and errors.append(m.text))
        pg.goto(server + "/")
        pg.wait_for_selector(READY, state="attached", timeout=60_000)
        # the histograms sit side by side on a wide screen
        boxes = [pg.locator("#histograms .card").nth(i).bounding_box() for i in range(3)]
        assert len({round(b["y"]) for b in boxes}) == 1
        assert errors == []
        screenshot(pg, "distributions-large-screen")
    finally:
        ctx.close()


def test_clicking_a_bar_selects_a_profile_of_that_bin(page, table) -> None:  # noqa: ANN001
    open_dashboard(page)
    assert selected_id(page) == ""
    plot = page.locator("#histograms .plot").first
    bar = plot.locator(".bars path").nth(0)
    bar.click(force=True)
    pid = wait_selected(page)
    assert pid
    assert hash_profile(page) == pid
    # the profile belongs to the clicked (first) bin
    x0, width = plot.evaluate("d => [d.data[0].x[0], d.data[0].width]")
    i = table["ids"].index(pid)
    err = table["total_nm"][f"{table['asterisms_arcmin'][0]:g}"][i]
    assert x0 - width / 2 - 1e-6 <= err <= x0 + width / 2 + 1e-6
    # the profile plot now shows that profile, as the API serves it
    detail = get_json(page.base + f"/api/v1/databases/default/profiles/{pid}")
    trace = profile_trace(page)
    assert pid in trace["name"]
    assert trace["y"] == pytest.approx([h / 1000 for h in detail["heights_m"]])
    positive = [(a, b) for a, b in zip(trace["x"], detail["cn2dh"], strict=True) if b > 0]
    assert all(a == pytest.approx(b) for a, b in positive)
    assert page.locator("#sel-id").inner_text() == pid
    assert page.console.errors == []


def test_clicking_a_point_in_the_density_plot_selects_it(page, table) -> None:  # noqa: ANN001
    open_dashboard(page)
    shown = page.evaluate("Number(document.querySelector('#density-asterism').value)")
    k = table["asterisms_arcmin"].index(shown)
    r0_cm = np.array(table["r0_m"]) * 100
    err = np.array(table["total_nm"][f"{table['asterisms_arcmin'][k]:g}"])
    # pick the profile farthest from its neighbours in pixels, so the click is unambiguous
    px = page.locator("#plot-density").evaluate(
        "(d, xy) => { const X = d._fullLayout.xaxis, Y = d._fullLayout.yaxis;"
        " return xy[0].map((x, i) => [X._offset + X.c2p(x), Y._offset + Y.c2p(xy[1][i])]); }",
        [r0_cm.tolist(), err.tolist()])
    p = np.array(px)
    dist = np.sqrt(((p[:, None, :] - p[None, :, :]) ** 2).sum(-1))
    np.fill_diagonal(dist, np.inf)
    target = int(np.argmax(dist.min(1)))
    box = page.locator("#plot-density").bounding_box()
    page.mouse.move(box["x"] + p[target, 0], box["y"] + p[target, 1])
    page.mouse.click(box["x"] + p[target, 0], box["y"] + p[target, 1])
    pid = wait_selected(page)
    assert pid == table["ids"][target]
    assert hash_profile(page) == pid
    assert pid in profile_trace(page)["name"]
    # the selection shows on every distribution plot
    markers = page.locator(".selection-marker:not([hidden])")
    assert markers.count() == len(table["asterisms_arcmin"]) + 2
    screenshot(page, "selection")
    assert page.console.errors == []


def test_a_link_with_a_profile_restores_the_selection(page, table) -> None:  # noqa: ANN001
    pid = table["ids"][len(table["ids"]) // 3]
    open_dashboard(page, f"#profile={pid}")
    assert wait_selected(page, pid) == pid
    assert page.locator("#sel-id").inner_text() == pid
    assert pid in profile_trace(page)["name"]
    # the ring on the percentile plot sits at the profile's percentiles
    ring = page.locator("#card-percentiles .selection-marker")
    assert ring.is_visible()
    # an unknown id is said in words, not ignored
    open_dashboard(page, "#profile=no-such-profile")
    page.wait_for_selector("#errors .error")
    assert "no-such-profile" in page.locator("#errors").inner_text()


def test_percentile_picker_returns_the_best_single_profile(page, table) -> None:  # noqa: ANN001
    open_dashboard(page)
    targets = {"#pick-error": 80, "#pick-r0": 30, "#pick-theta0": 60}
    for sel, v in targets.items():
        page.locator(sel).fill(str(v))
    # the answer of POST /select for these targets is on the screen
    page.wait_for_function("(() => { const l = document.querySelector('#pick-results');"
                           " return l.dataset.ready && l.dataset.ready === l.dataset.key"
                           " && l.dataset.key.includes('[80,30,60]'); })()")
    a = float(page.locator("#pick-asterism").input_value())
    # independent reference: mid-rank percentiles (scipy) and the RMS distance in percentage points
    cols = [np.array(table["total_nm"][f"{a:g}"]), np.array(table["r0_m"]),
            np.array(table["theta0_arcsec"])]
    pct = [np.array([stats.percentileofscore(c, v, kind="mean") for v in c]) for c in cols]
    d = np.sqrt(sum((p - t) ** 2 for p, t in zip(pct, targets.values(), strict=True)) / 3)
    order = np.argsort(d, kind="stable")
    first = page.locator("#pick-results li").first
    got = first.get_attribute("data-id")
    # a tie at the top may be broken either way
    assert got == table["ids"][order[0]] or math.isclose(
        d[table["ids"].index(got)], d[order[0]], rel_tol=1e-9)
    # beside it, how its error percentile moves over the database's asterisms
    row = table["ids"].index(got)
    track = [stats.percentileofscore(np.array(col), col[row], kind="mean")
             for col in table["total_nm"].values()]
    span = first.locator(".pick-stability")
    assert math.isclose(float(span.get_attribute("data-low")), min(track), abs_tol=1e-9)
    assert math.isclose(float(span.get_attribute("data-high")), max(track), abs_tol=1e-9)
    assert f"p{min(track):.0f}..p{max(track):.0f} over" in span.inner_text()
    page.locator("#pick-best").click()
    assert wait_selected(page, got) == got
    assert hash_profile(page) == got
    screenshot(page, "picker")


def test_changing_the_asterism_diameter_recomputes_for_the_new_system(page, table) -> None:  # noqa: ANN001
    open_dashboard(page)
    before = page.evaluate("document.body.dataset.systemKey")
    # the what-if slider released at 3′, its whole-database answer, then every plot for it
    page.evaluate("""() => { const s = document.querySelector('#wi-asterism_arcmin'); s.value = '3';
        s.dispatchEvent(new Event('input')); s.dispatchEvent(new Event('change')); }""")
    page.wait_for_selector("#whatif-card[data-kind='database']", state="attached",
                           timeout=180_000)
    page.locator("#wi-apply").click()
    page.wait_for_selector("#histograms .card[data-asterism='3']", state="attached",
                           timeout=180_000)
    page.wait_for_selector("body[data-busy='false']", state="attached", timeout=180_000)
    assert page.evaluate("document.body.dataset.systemKey") != before
    cards = page.locator("#histograms .card")
    assert cards.count() == 1
    new_db = page.evaluate("document.body.dataset.database")
    assert new_db != "default"
    new_table = get_json(page.base + f"/api/v1/databases/{new_db}/table")
    assert new_table["asterisms_arcmin"] == [3.0]
    # the histogram is of the new errors, and it says which system it shows
    counts = cards.first.locator(".plot").evaluate("d => d.data[0].y")
    assert sum(counts) == len(table["ids"])
    med = cards.first.locator(".plot").evaluate(
        "d => d.data.find(t => (t.name || '').startsWith('database median')).x[0]")
    assert med == pytest.approx(float(np.median(new_table["total_nm"]["3"])), rel=1e-9)
    title = cards.first.locator("h2").inner_text()
    assert "Θ = 3′" in title
    summary = next(d for d in get_json(page.base + "/api/v1/databases") if d["id"] == new_db)
    assert summary["name"] in cards.first.locator(".system-tag").inner_text()
    assert "Θ = 3′" in page.locator("#sys-shown").inner_text()
    # errors at 3′ lie between those at 2′ and 4′ for every profile (monotonic in Θ)
    e2 = np.array(table["total_nm"]["2"])
    e3 = np.array(new_table["total_nm"]["3"])
    e4 = np.array(table["total_nm"]["4"])
    assert np.all((e2 <= e3 * (1 + 1e-9)) & (e3 <= e4 * (1 + 1e-9)))
    assert "asterisms_arcmin=3" in page.evaluate("location.hash")
    # one asterism: the percentile plot names nobody as having moved, and says why
    pct = page.locator("#plot-percentiles").evaluate(
        "d => ({moved: d.data.find(t => t.name === 'moved most').x.length,"
        " notes: (d.layout.annotations || []).map(a => a.text)})")
    assert pct["moved"] == 0
    assert any("one asterism" in t for t in pct["notes"]), pct["notes"]
    screenshot(page, "another-system")
    # going back is instant: no new job, the cached table is drawn again
    jobs: list[str] = []
    page.on("request", lambda r: "/api/v1/jobs" in r.url and jobs.append(r.url))
    page.locator("#sys-history button", has_text="as built").click()
    page.wait_for_selector("#histograms .card[data-asterism='4']", state="attached")
    assert page.locator("#histograms .card").count() == len(table["asterisms_arcmin"])
    assert jobs == []
    assert page.console.errors == []


def test_first_paint_fetches_everything_once_and_in_parallel(page) -> None:  # noqa: ANN001
    requests: list[str] = []
    page.on("request", lambda r: requests.append(r.url.removeprefix(page.base)))
    open_dashboard(page)
    plotly_url = get_json(page.base + "/api/v1/health")["plotly_url"]
    # plotly.js comes from the script tag the server wrote: no /health round trip first
    assert "/api/v1/health" not in requests
    assert requests.count(plotly_url) == 1
    # the page's fetch() calls took the preloaded answers instead of asking again
    for path in ("/api/v1/databases", "/api/v1/databases/default/table",
                 "/api/v1/databases/default/comparisons"):
        assert requests.count(path) == 1, (path, requests)
    timing = page.evaluate(
        "(() => { const r = Object.fromEntries(performance.getEntriesByType('resource')"
        ".map(e => [e.name.replace(location.origin, ''), e.startTime]));"
        " const m = Object.fromEntries(performance.getEntriesByType('mark')"
        ".map(e => [e.name, e.startTime])); return {r, m}; })()")
    # the table and plotly.js are requested while the page is parsed, before any module runs
    # (the module scripts are requested with them, so none of them can have run yet)
    first_module = timing["r"]["/js/app.js"]
    for path in (plotly_url, "/api/v1/databases/default/table"):
        assert timing["r"][path] <= first_module + 50, (path, timing["r"])
    m = timing["m"]
    assert (m["tomoscope:table-fetched"] <= m["tomoscope:histograms-drawn"]
            <= m["tomoscope:first-meaningful-paint"] <= m["tomoscope:all-plots-drawn"])
    assert page.console.errors == [], page.console.errors


@pytest.mark.parametrize("view", ["scaling", "averaging", "compression"])
def test_the_study_views_draw(page, table, view) -> None:  # noqa: ANN001
    """Each study tab fetches its analysis, draws it (and says what it shows), puts the view in
    the address, and leaves no error."""
    open_dashboard(page, "#profile=" + table["ids"][len(table["ids"]) // 2])
    wait_selected(page)
    page.locator(f".tabs a[data-view='{view}']").click()
    plot = page.locator(f"#plot-{view}")
    page.wait_for_selector(f"#plot-{view}[data-drawn='true']", state="attached", timeout=120_000)
    assert page.locator(f"#view-{view}").is_visible()
    assert page.locator("#view-distributions").is_hidden()
    traces = plot.evaluate("d => d.data.map(t => ({n: (t.y || []).length, name: t.name || ''}))")
    assert traces and all(t["n"] > 0 for t in traces), traces
    assert plot.locator(".scatterlayer .trace").count() > 0  # drawn, not just data
    # titled once (the card's header), with the system it shows on the line below
    card = page.locator(f"#view-{view} .card")
    assert card.locator("h2").inner_text() and card.locator(".system-tag").inner_text()
    assert not plot.evaluate("d => d.layout.title && d.layout.title.text")
    assert f"view={view}" in page.evaluate("location.hash")
    assert page.locator("#errors .error").count() == 0
    assert page.console.errors == [], page.console.errors
    screenshot(page, f"view-{view}")


def test_the_selected_profile_and_a_plot_are_exported(page, table) -> None:  # noqa: ANN001
    """The download links give the selected profile as JSON, CSV, FITS and a TipTop ini, and a
    plot's PNG button gives a PNG: the files a user walks away with."""
    from pathlib import Path

    pid = table["ids"][len(table["ids"]) // 3]
    open_dashboard(page, "#profile=" + pid)
    wait_selected(page, pid)
    page.wait_for_selector("#selection-body:not([hidden])", state="visible")
    got = {}
    for fmt in ("json", "csv", "fits", "ini"):
        with page.expect_download() as info:
            page.locator(f"#sel-downloads a[data-format='{fmt}']").click()
        dl = info.value
        assert dl.suggested_filename.endswith(f".{fmt}"), dl.suggested_filename
        got[fmt] = Path(dl.path()).read_bytes()
    body = json.loads(got["json"])
    assert body["id"] == pid
    assert len(body["cn2dh"]) == len(body["heights_m"]) > 1
    assert pid in got["csv"].decode()
    assert got["fits"].startswith(b"SIMPLE  =")
    for section in (b"[telescope]", b"[atmosphere]", b"[sources_HO]", b"[sensor_HO]", b"[DM]"):
        assert section in got["ini"]
    # an SVG plot and a WebGL one
    for card, name in (("#card-profile", "profile"), ("#card-density", "density")):
        page.wait_for_selector(f"{card} .plot[data-drawn]", state="attached")
        with page.expect_download() as info:
            page.locator(f"{card} [data-png='{name}']").click()
        png = info.value
        assert png.suggested_filename == f"tomoscope-{name}.png"
        data = Path(png.path()).read_bytes()
        assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 10_000
    assert page.console.errors == [], page.console.errors


def test_a_large_database_paints_from_the_servers_aggregates(page, large_server, table) -> None:  # noqa: ANN001
    """Above the server's threshold (lowered here to 50 profiles) the first paint is drawn from
    the histograms of every profile and a stratified subset of the points."""
    from browser_helpers import DECIMATED_POINTS

    requests: list[str] = []
    page.on("request", lambda r: requests.append(r.url))
    page.goto(large_server + "/")
    page.wait_for_selector(READY, state="attached")
    assert page.console.errors == []
    n = len(table["ids"])
    assert any(u.endswith("/databases/default/table?points=auto") for u in requests)
    assert not any(u.endswith("/databases/default/table") for u in requests)
    assert page.evaluate(
        "performance.getEntriesByName('tomoscope:first-meaningful-paint').length") == 1
    agg = get_json(large_server + "/api/v1/databases/default/histograms")["histograms"]
    cards = page.locator("#histograms .card")
    assert cards.count() == len(agg)
    for k, h in enumerate(agg):
        bars = cards.nth(k).locator(".plot").evaluate("d => d.data[0].y")
        assert bars == h["counts"] and sum(bars) == n  # every profile, binned by the server
        assert cards.nth(k).locator(".plot .bars path").count() > 0
    shown = page.locator("#plot-density").evaluate("d => d.data[0].x.length")
    assert DECIMATED_POINTS * 0.75 <= shown < n
    assert f"{n} profiles ({shown} of them drawn" in page.locator("#status").inner_text()
    # a bar selects a profile that is among the points drawn
    page.locator("#histograms .card .plot").first.evaluate(
        "d => d.emit('plotly_click', {points: [{curveNumber: 0, pointNumber: 0,"
        " customdata: d.data[0].customdata.find(r => r >= 0), data: d.data[0]}]})")
    chosen = wait_selected(page)
    assert chosen in table["ids"]
    # the picker's choices and a profile outside the subset sent: their points asked of the
    # server, drawn in the scatter plots, the selected one ringed on every plot
    sent = set(page.locator("#plot-density").evaluate("d => d.data[0].hovertext"))
    page.wait_for_selector("#pick-results[data-ready] li", state="attached")
    choices = page.locator("#pick-results li").evaluate_all("ls => ls.map(l => l.dataset.id)")
    assert choices
    for plot in ("#plot-density", "#plot-percentiles"):
        page.wait_for_function(
            f"ids => ids.every(id => document.querySelector('{plot}').data[0].hovertext"
            ".includes(id))", arg=choices)
    outside = next(i for i in table["ids"] if i not in sent and i not in choices)
    page.evaluate(f"location.hash = 'profile={outside}'")
    assert wait_selected(page, outside) == outside
    row = table["ids"].index(outside)
    k = (len(table["asterisms_arcmin"]) - 1) // 2  # the asterism the density shows first
    keys = [f"{a:g}" for a in table["asterisms_arcmin"]]
    page.wait_for_function(
        "id => document.querySelector('#plot-percentiles').data[0].hovertext.includes(id)",
        arg=outside)
    spec = {sel: page.locator(sel).evaluate("d => d._selection") for sel in (
        "#plot-density", "#plot-percentiles", "#plot-hist-0")}
    assert spec["#plot-density"]["x"] == pytest.approx(table["r0_m"][row] * 100)
    assert spec["#plot-density"]["y"] == pytest.approx(table["total_nm"][keys[k]][row])
    assert spec["#plot-hist-0"]["x"] == pytest.approx(table["total_nm"][keys[0]][row])
    for axis, key in (("x", keys[0]), ("y", keys[-1])):  # the percentile plot's Θ a and b
        err = np.asarray(table["total_nm"][key])
        v = err[row]
        mid = 100 * (np.sum(err < v) + 0.5 * np.sum(err == v)) / n  # among every profile
        assert spec["#plot-percentiles"][axis] == pytest.approx(mid, abs=1e-9)
    assert page.console.errors == []
    # a zoom on the density plot draws every profile of the window, asked of the server
    key = f"{table['asterisms_arcmin'][k]:g}"
    r0 = np.asarray(table["r0_m"]) * 100  # the plot's cm
    err = np.asarray(table["total_nm"][key])
    # quantiles between data points: no point on a bound, where cm and m could round apart
    x0, x1 = (float(v) for v in np.quantile(r0, [0.305, 0.605]))
    y0, y1 = (float(v) for v in np.quantile(err, [0.15, 0.85]))
    page.locator("#plot-density").evaluate(
        f"d => Plotly.relayout(d, {{'xaxis.range': [{x0}, {x1}], 'yaxis.range': [{y0}, {y1}]}})")
    page.wait_for_function(
        "() => document.querySelector('#plot-density').data"
        ".some(t => String(t.name).startsWith('every profile in this window'))")
    got = page.locator("#plot-density").evaluate(
        "d => d.data.find(t => String(t.name).startsWith('every profile in this window'))"
        ".hovertext")
    inside = (r0 >= x0) & (r0 <= x1) & (err >= y0) & (err <= y1)
    assert 0 < inside.sum() <= DECIMATED_POINTS
    assert sorted(got) == sorted(np.asarray(table["ids"])[inside].tolist())
