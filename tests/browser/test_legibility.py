"""Every view legible after every change, at 1280×800 and 1600×1000: after each state change the
page can make (profile, parameter on x, units, asterisms, every tab, a system of one asterism
through "Show in every plot") no text of a plot leaves its graph or card, no two labels overlap,
no card scrolls sideways and no graph keeps a stale width; each card's PNG figure holds its title,
a key and the selected profile with nothing drawn outside the image. And the offline report,
opened in Chromium: every figure drawn by the dashboard's builders, with a title, axis titles,
every reference line named and the density's colour scale. Screenshots of every view go to
artifacts/screenshots/legibility-*.png."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from browser_helpers import READY, SCREENSHOTS

pytestmark = pytest.mark.browser

WIDTHS = {"1280": {"width": 1280, "height": 800}, "1600": {"width": 1600, "height": 1000}}
STUDIES = ("cumulative", "table", "pairs", "scaling", "averaging", "compression")
CHECKS = (Path(__file__).with_name("legibility_checks.js")).read_text("utf-8")


def _js(name: str) -> str:
    """One function expression of legibility_checks.js, by its section name."""
    m = re.search(rf"^//== {name}\n(.*?)(?=^//== |\Z)", CHECKS, re.S | re.M)
    assert m, name
    return "\n".join(ln for ln in m.group(1).splitlines() if not ln.startswith("//"))


PROBLEMS = _js("PROBLEMS")

EXPORTS = _js("EXPORTS")


def _settle(pg) -> None:  # noqa: ANN001
    pg.wait_for_function("document.body.dataset.busy !== 'true'"
                         " && !document.querySelector('main .view:not([hidden]) .card.loading')",
                         timeout=240_000)
    # the resize observer's redraw (150 ms) and plotly's own relayouts
    pg.wait_for_timeout(400)
    pg.wait_for_function("document.body.dataset.busy !== 'true'", timeout=240_000)


def _check(pg, what: str, pid: str | None, exports: bool = True) -> None:  # noqa: ANN001
    _settle(pg)
    problems = pg.evaluate(PROBLEMS)
    assert problems == [], (what, problems)
    if not exports:
        return
    for e in pg.evaluate(EXPORTS):
        assert e["outside"] == [], (what, e)
        assert e["title"].startswith(e["cardTitle"]), (what, e)
        assert len(e["legend"]) >= (1 if e["kind"] == "profile" else 2), (what, e)
        if pid and e["kind"] in ("histogram", "density", "percentiles", "cumulative"):
            assert any(pid in x for x in e["legend"]), (what, e)


@pytest.mark.parametrize("width", list(WIDTHS))
def test_every_view_is_legible_after_every_change(browser, server, table, width):  # noqa: ANN001
    pid = table["ids"][len(table["ids"]) // 3]
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    ctx = browser.new_context(viewport=WIDTHS[width], device_scale_factor=1)
    pg = ctx.new_page()
    pg.set_default_timeout(120_000)
    errors: list[str] = []
    pg.on("console", lambda m: m.type == "error" and errors.append(m.text))
    pg.on("pageerror", lambda e: errors.append(f"uncaught: {e}"))
    try:
        pg.goto(server + f"/#profile={pid}")
        pg.wait_for_selector(READY, state="attached")
        pg.wait_for_function("[...document.querySelectorAll('#histograms .plot')].every(d => d.data"
                             " && d.data.some(t => (t.name || '').startsWith('log-normal')))")
        _check(pg, "first load", pid)
        for x in ("theta0", "heff", "gl", "r0"):
            pg.locator("#density-x").select_option(x)
            pg.wait_for_function(f"location.hash.includes('x={x}') || '{x}' === 'r0'")
            _check(pg, f"density against {x}", pid, exports=x == "gl")
        a = table["asterisms_arcmin"]
        pg.locator("#pct-b").select_option(f"{a[0]:g}")  # the same asterism on both axes: a note
        _check(pg, "same asterism twice", pid, exports=False)
        pg.locator("#pct-b").select_option(f"{a[-1]:g}")
        pg.locator("#density-asterism").select_option(f"{a[-1]:g}")
        _check(pg, "another asterism", pid, exports=False)
        pg.locator("#units").select_option("H")
        pg.wait_for_function("document.querySelector('#histograms .plot').layout.xaxis.title.text"
                             ".includes('Strehl')")
        assert pg.locator("#strehl-note").is_visible()
        assert "servo-lag" in pg.locator("#strehl-note").inner_text()
        _check(pg, "Strehl in H", pid)
        pg.screenshot(path=str(SCREENSHOTS / f"legibility-distributions-strehl-{width}.png"),
                      full_page=True)
        for view in STUDIES:
            pg.locator(f".tabs a[data-view='{view}']").click()
            pg.wait_for_function(f"document.body.dataset.view === '{view}'")
            if pg.locator(f"#view-{view} .plot").count():
                pg.wait_for_selector(f"#view-{view} .plot[data-drawn='true']", state="attached",
                                     timeout=240_000)
            _check(pg, f"view {view}", pid)
            pg.screenshot(path=str(SCREENSHOTS / f"legibility-{view}-{width}.png"),
                          full_page=True)
        # the compression view shows the selected profile compressed, the scaling view the
        # database's quartiles and a key entry for the dotted fits
        names = pg.locator("#plot-compression").evaluate("d => d.data.map(t => t.name)")
        assert any(pid in n for n in names), names
        pg.locator(".tabs a[data-view='scaling']").click()
        _settle(pg)
        names = pg.locator("#plot-scaling").evaluate(
            "d => d.data.filter(t => t.showlegend !== false).map(t => t.name)")
        assert any("quartiles" in n for n in names) and any("fit" in n for n in names), names
        pg.locator("#units").select_option("nm")
        pg.locator(".tabs a[data-view='distributions']").click()
        _check(pg, "back to the distributions", pid)
        pg.screenshot(path=str(SCREENSHOTS / f"legibility-distributions-{width}.png"),
                      full_page=True)
        # a system of one asterism, shown in every plot: the cards change number and width
        pg.evaluate("""() => { const s = document.querySelector('#wi-asterism_arcmin');
            s.value = '3'; s.dispatchEvent(new Event('input'));
            s.dispatchEvent(new Event('change')); }""")
        pg.wait_for_selector("#whatif-card[data-kind='database']", state="attached",
                             timeout=240_000)
        pg.locator("#wi-apply").click()
        pg.wait_for_selector("#histograms .card[data-asterism='3']", state="attached",
                             timeout=240_000)
        assert pg.locator("#histograms .card").count() == 1
        _check(pg, "one-asterism system", pid)
        pg.screenshot(path=str(SCREENSHOTS / f"legibility-one-asterism-{width}.png"),
                      full_page=True)
        assert errors == []
    finally:
        ctx.close()


REPORT_CHECK = _js("REPORT_CHECK")


def test_the_offline_report_is_drawn_by_the_dashboards_builders(browser, small_db, tmp_path):  # noqa: ANN001
    from tomoscope.api.report import ReportOptions, build_report

    html = build_report(small_db, ReportOptions(compression_sample=3, compression_layers=(1, 5)))
    path = tmp_path / "report.html"
    path.write_text(html, "utf-8")
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    pg = browser.new_page(viewport={"width": 1200, "height": 900})
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(f"uncaught: {e}"))
    try:
        pg.goto(path.as_uri())
        pg.wait_for_selector(READY, state="attached", timeout=120_000)
        figs = pg.evaluate(REPORT_CHECK)
        pg.screenshot(path=str(SCREENSHOTS / "legibility-report.png"), full_page=True)
        builders = {f["builder"] for f in figs}
        assert {"histogram", "cumulative", "percentiles", "density", "pairs", "scaling",
                "averaging", "compression", "explain"} <= builders, builders
        n_ast = len(small_db.asterisms_arcmin)
        assert sum(f["builder"] == "histogram" for f in figs) == n_ast
        named = 0
        for f in figs:
            assert f["drawn"] and f["title"], f["builder"]
            assert f["axes"] and all(a["title"] for a in f["axes"]), (f["builder"], f["axes"])
            # every axis title is on the page, not only in the layout
            assert len([s for s in f["shown"] if s]) >= len(f["axes"]), (f["builder"], f["shown"])
            assert f["outside"] == [], (f["builder"], f["outside"])
            for line in f["lines"]:
                # each reference line has a name (hover) and its group a key entry
                assert line["name"] and len(line["names"]) == 2 * line["n"], line
                assert all(line["names"]), line
            if f["builder"] == "histogram":
                # the ESO and category lines are labelled on the figure, at their line
                xs = [a["x"] for a in f["labels"] if isinstance(a["x"], (int, float))]
                for line in f["lines"]:
                    if line["name"] in ("ESO 35-layer", "category means"):
                        for x in line["xs"]:
                            assert any(abs(x - lx) < 1e-9 for lx in xs), (line["name"], x)
                            named += 1
            if f["builder"] == "density":
                assert f["scale"], "the density has no colour scale"
        # every ESO and category profile of the database at every asterism (two points per
        # line); a category without members is left out of the database, so not drawn
        refs = [c for c in small_db.comparisons if c.kind in ("eso35", "category")]
        assert sum(c.kind == "eso35" for c in refs) == 5 and len(refs) >= 6, refs
        assert named == 2 * len(refs) * n_ast
        assert errors == []
    finally:
        pg.close()
