"""Figures a person can read, at 1280×800 and 1600×1000: the density's contours and comparison
markers drawn above the points (checked on the pixels), no two labels overlapping on the
histograms and the percentile plot, one header line per card, exported PNGs with the selected
profile and a key, the browser's statistics equal to the API's, the address driving the screen,
and a screenshot of every view."""

from __future__ import annotations

import base64
import json
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from browser_helpers import READY, SCREENSHOTS, get_json

from tomoscope.analysis.distribution import percentile_of

pytestmark = pytest.mark.browser

WIDTHS = {"1280": {"width": 1280, "height": 800}, "1600": {"width": 1600, "height": 1000}}
VIEWS = ("distributions", "cumulative", "table", "pairs", "scaling", "averaging", "compression")


def _open(browser, server: str, size: dict, fragment: str = ""):  # noqa: ANN001, ANN202
    ctx = browser.new_context(viewport=size, device_scale_factor=1, accept_downloads=True)
    pg = ctx.new_page()
    pg.set_default_timeout(120_000)
    errors: list[str] = []
    pg.on("console", lambda m: m.type == "error" and errors.append(m.text))
    pg.on("pageerror", lambda e: errors.append(f"uncaught: {e}"))
    pg.goto(server + "/" + fragment)
    pg.wait_for_selector(READY, state="attached")
    pg.wait_for_function("document.body.dataset.busy !== 'true'")
    return ctx, pg, errors


def _boxes_overlap(boxes: list[dict]) -> list[tuple[str, str]]:
    bad = []
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            w = min(a["right"], b["right"]) - max(a["left"], b["left"])
            h = min(a["bottom"], b["bottom"]) - max(a["top"], b["top"])
            if w > 0.5 and h > 0.5:
                bad.append((a["text"], b["text"]))
    return bad


LABEL_BOXES = """(div) => {
  const out = [...div.querySelectorAll('.annotation-text-g')].map(g => {
    const r = g.getBoundingClientRect();
    return {text: g.textContent, left: r.left, right: r.right, top: r.top, bottom: r.bottom};
  });
  const m = div.parentElement.querySelector('.selection-marker:not([hidden]) span');
  if (m) { const r = m.getBoundingClientRect();
    out.push({text: 'selected ' + m.textContent, left: r.left, right: r.right, top: r.top,
      bottom: r.bottom}); }
  return out.filter(b => b.right > b.left);
}"""


@pytest.mark.parametrize("width", list(WIDTHS))
def test_labels_never_overlap_and_every_card_has_one_header_line(browser, server, table, width):  # noqa: ANN001
    pid = table["ids"][len(table["ids"]) // 2]
    ctx, pg, errors = _open(browser, server, WIDTHS[width], f"#profile={pid}")
    try:
        pg.wait_for_selector(f"body[data-selected='{pid}']", state="attached")
        # the log-normal fits arrive after the first paint: wait for the redraw with them
        pg.wait_for_function("[...document.querySelectorAll('#histograms .plot')].every("
                             "d => d.data && d.data.some("
                             "t => (t.name || '').startsWith('log-normal')))")
        plots = ["#histograms .plot", "#plot-percentiles", "#plot-density"]
        n_labels = 0
        for sel in plots:
            for k in range(pg.locator(sel).count()):
                div = pg.locator(sel).nth(k)
                boxes = div.evaluate(LABEL_BOXES)
                n_labels += len(boxes)
                if sel == "#plot-density":
                    # crowded around the medians: there the selection's label may have to sit
                    # on another; the plot's own labels never overlap
                    check = [b for b in boxes if not b["text"].startswith("selected ")]
                else:
                    check = boxes
                assert _boxes_overlap(check) == [], (sel, k, _boxes_overlap(check))
                # and every label inside its graph
                gb = div.bounding_box()
                for b in boxes:
                    assert b["left"] >= gb["x"] - 1 and b["right"] <= gb["x"] + gb["width"] + 1, b
                    assert b["top"] >= gb["y"] - 1 and b["bottom"] <= gb["y"] + gb["height"] + 1, b
        # the ESO and category labels are there to be checked (9 per histogram)
        assert n_labels >= 9 * len(table["asterisms_arcmin"])
        # the histograms' labels start at their line: its pixel position within 2 px
        hist = pg.locator("#histograms .plot").first
        offsets = hist.evaluate("""d => d.layout.annotations.filter(a => a.xref === 'x').map(a => {
            const g = [...d.querySelectorAll('.annotation')].find(e => e.textContent === a.text);
            const X = d._fullLayout.xaxis; const r = d.getBoundingClientRect();
            return g.querySelector('.annotation-text-g').getBoundingClientRect().left
              - (r.left + X._offset + X.c2p(a.x)); })""")
        assert offsets and all(-3 <= o <= 4 for o in offsets), offsets
        # one header line per card: the title, its controls and the PNG button on one line,
        # the title not cut, no plotly title repeating it
        heads = pg.evaluate("""[...document.querySelectorAll('#view-distributions .card')]
          .filter(c => c.offsetParent).map(c => {
            const h = c.querySelector('header h2').getBoundingClientRect();
            const b = c.querySelector('header [data-png]').getBoundingClientRect();
            const t = c.querySelector('header h2');
            const d = c.querySelector('.plot');
            return {title: t.textContent, cut: t.scrollWidth > t.clientWidth + 1,
                    sameLine: b.top < h.bottom && h.top < b.bottom,
                    plotlyTitle: Boolean(d && d.layout && d.layout.title &&
                      d.layout.title.text)}; })""")
        assert len(heads) >= 7
        for h in heads:
            assert h["sameLine"] and not h["cut"] and not h["plotlyTitle"], h
        # a legend never sits on its x-axis title
        clashes = pg.evaluate("""[...document.querySelectorAll(
          '#view-distributions .plot[data-drawn]')]
          .map(d => { const l = d.querySelector('.legend'), x = d.querySelector('.xtitle');
            if (!l || !x) return null; const a = l.getBoundingClientRect(), b =
              x.getBoundingClientRect();
            return (a.left < b.right && b.left < a.right && a.top < b.bottom && b.top <
              a.bottom) ? d.id : null; })
          .filter(Boolean)""")
        assert clashes == []
        assert errors == []
    finally:
        ctx.close()




def _rgb(hexcolour: str) -> np.ndarray:
    h = hexcolour.lstrip("#")
    return np.array([int(h[i:i + 2], 16) for i in (0, 2, 4)], dtype=float)


def _decode_png(pg, png: bytes) -> np.ndarray:  # noqa: ANN001
    """RGB pixels of a PNG, decoded by the browser (no imaging library needed)."""
    url = "data:image/png;base64," + base64.b64encode(png).decode()
    flat = pg.evaluate("""async (url) => {
      const img = new Image(); img.src = url; await img.decode();
      const c = document.createElement('canvas'); c.width = img.width; c.height = img.height;
      const g = c.getContext('2d'); g.drawImage(img, 0, 0);
      const d = g.getImageData(0, 0, c.width, c.height).data;
      const rgb = []; for (let i = 0; i < d.length; i += 4) rgb.push(d[i], d[i + 1], d[i + 2]);
      return {w: c.width, h: c.height, rgb}; }""", url)
    return np.array(flat["rgb"], dtype=float).reshape(flat["h"], flat["w"], 3)


def _count_colour(pg, png: bytes, rgb: np.ndarray, tol: float) -> int:  # noqa: ANN001
    """Pixels of a PNG within ``tol`` of colour ``rgb``, counted by the browser."""
    url = "data:image/png;base64," + base64.b64encode(png).decode()
    return int(pg.evaluate("""async ([url, c, tol]) => {
      const img = new Image(); img.src = url; await img.decode();
      const cv = document.createElement('canvas'); cv.width = img.width; cv.height = img.height;
      const g = cv.getContext('2d'); g.drawImage(img, 0, 0);
      const d = g.getImageData(0, 0, cv.width, cv.height).data; let n = 0;
      for (let i = 0; i < d.length; i += 4) {
        if (Math.hypot(d[i] - c[0], d[i + 1] - c[1], d[i + 2] - c[2]) < tol) n += 1; }
      return n; }""", [url, rgb.tolist(), tol]))


@pytest.mark.parametrize("width", list(WIDTHS))
def test_density_contours_and_markers_are_drawn_above_the_points(browser, server, width):  # noqa: ANN001
    ctx, pg, errors = _open(browser, server, WIDTHS[width])
    try:
        div = pg.locator("#plot-density")
        info = div.evaluate("""d => {
          const X = d._fullLayout.xaxis, Y = d._fullLayout.yaxis;
          const px = (x, y) => [X._offset + X.c2p(x), Y._offset + Y.c2p(y)];
          const markers = [], contours = [];
          d.data.forEach((t, i) => {
            if (i === 0) return;
            if (t.legendgroup === 'contours') t.x.forEach((x, j) => { if (x !== null)
              contours.push(px(x, t.y[j])); });
            else if (t.mode === 'markers') t.x.forEach((x, j) => markers.push({trace: i, name:
              t.name,
              colour: t.marker.line && t.name === 'database medians' ? t.marker.line.color :
                t.marker.color,
              p: px(x, t.y[j])}));
          });
          const labels = [...d.querySelectorAll('.annotation-text-g')].map(g => {
            const r = g.getBoundingClientRect(), b = d.getBoundingClientRect();
            return [r.left - b.left, r.top - b.top, r.right - b.left, r.bottom - b.top]; });
          const gl = d.querySelector('.gl-container');
          const svg = d.querySelector('.main-svg');
          return {types: d.data.map(t => t.type), markers, contours, labels,
                  glZ: gl ? getComputedStyle(gl).zIndex : null, svgZ: getComputedStyle(svg).zIndex,
                  points: d.data[0].marker.color}; }""")
        # the points are the first trace; everything after them is SVG
        assert info["types"][0] in ("scatter", "scattergl")
        assert all(t == "scatter" for t in info["types"][1:])
        if info["types"][0] == "scattergl":
            # the WebGL canvas is stacked below the SVG layers
            assert info["glZ"] is not None and int(info["glZ"]) < int(info["svgZ"])
        pixels = _decode_png(pg, div.screenshot())
        points = _rgb(info["points"])

        def near(p, r=1):  # noqa: ANN001, ANN202
            x, y = int(round(p[0])), int(round(p[1]))
            return pixels[max(0, y - r):y + r + 1, max(0, x - r):x + r + 1].reshape(-1, 3)

        # every comparison marker and the medians' cross not covered by a later marker shows its
        # own colour, not the points' blue
        ms = info["markers"]
        checked = 0
        for i, m in enumerate(ms):
            later = [o for o in ms[i + 1:]
                     if np.hypot(o["p"][0] - m["p"][0], o["p"][1] - m["p"][1]) < 9]
            if later or not m["colour"]:
                continue
            want = _rgb(m["colour"])
            got = near(m["p"])
            d_want = np.min(np.linalg.norm(got - want, axis=1))
            d_points = np.min(np.linalg.norm(got - points, axis=1))
            assert d_want < 60 and d_want < d_points, (m["name"], got.tolist(), m["colour"])
            checked += 1
        assert checked >= 8
        # the contour lines are dark wherever no marker or label sits on them
        def free(p):  # noqa: ANN001, ANN202
            if any(np.hypot(o["p"][0] - p[0], o["p"][1] - p[1]) < 9 for o in ms):
                return False
            return not any(b[0] - 2 <= p[0] <= b[2] + 2 and b[1] - 2 <= p[1] <= b[3] + 2
                           for b in info["labels"])

        samples = [p for p in info["contours"] if free(p)]
        assert len(samples) > 30  # vertices of the three lines clear of markers and labels
        # dark grey, not the points' blue (whose brightest channel is ~170 where they pile up)
        dark = [near(p).max(axis=1).min() < 130 for p in samples]
        assert np.mean(dark) > 0.9, np.mean(dark)
        assert errors == []
    finally:
        ctx.close()


def test_exported_pngs_hold_the_selection_and_a_key(browser, server, table, tmp_path):  # noqa: ANN001
    pid = table["ids"][len(table["ids"]) // 4]
    ctx, pg, errors = _open(browser, server, WIDTHS["1600"], f"#profile={pid}")
    try:
        pg.wait_for_selector(f"body[data-selected='{pid}']", state="attached")
        pg.wait_for_selector("#plot-profile[data-drawn]", state="attached")
        cards = {"histogram": "#histograms .card", "density": "#card-density",
                 "percentiles": "#card-percentiles", "profile": "#card-profile"}
        selected = _rgb("#e4572e")
        for name, card in cards.items():
            plot = pg.locator(f"{card} .plot").first
            fig = plot.evaluate("async d => (await import('/js/app.js')).exportFigureOf(d)")
            names = [t.get("name", "") for t in fig["data"]]
            assert any(pid in n for n in names), (name, names)
            assert fig["layout"]["showlegend"] is True
            # rendered as SVG: the key names the selected profile, and the title is inside
            svg = plot.evaluate("""async d => { const f =
              (await import('/js/app.js')).exportFigureOf(d);
              const url = await Plotly.toImage(f, {format: 'svg', width: 1100, height: 720});
              const text = decodeURIComponent(url.slice(url.indexOf(',') + 1));
              const host = document.createElement('div'); host.innerHTML = text;
                document.body.append(host);
              const s = host.querySelector('svg'), r = s.getBoundingClientRect();
              const t = s.querySelector('.gtitle').getBoundingClientRect();
              const legend = [...s.querySelectorAll('.legendtext')].map(e => e.textContent);
              host.remove();
              return {legend, titleTop: t.top - r.top, titleBottom: t.bottom - r.top,
                      title: f.layout.title.text}; }""")
            assert any(pid in x for x in svg["legend"]), (name, svg["legend"])
            # a key of every trace shown (the profile plot shows the one profile, no overlay)
            assert len(svg["legend"]) >= (1 if name == "profile" else 3), svg["legend"]
            assert 0 <= svg["titleTop"] and svg["titleBottom"] < 100, svg
            # the PNG the button gives: the selected profile's colour is in it
            with pg.expect_download() as dl:
                pg.locator(f"{card} [data-png]").first.click()
            png = Path(dl.value.path()).read_bytes()
            assert png.startswith(b"\x89PNG")
            hits = _count_colour(pg, png, selected, 40)
            assert hits > 50, (name, hits)
        assert errors == []
    finally:
        ctx.close()


def test_the_browsers_statistics_are_the_apis(browser, server, table):  # noqa: ANN001
    ctx, pg, errors = _open(browser, server, WIDTHS["1600"])
    try:
        asterisms = table["asterisms_arcmin"]
        # percentile ranks (mid-rank) against /percentiles
        pct = pg.evaluate("(async () => { const b = (await import('/js/app.js')).app.current;"
                          " return b.pct.map(c => Array.from(c)); })()")
        api = get_json(server + "/api/v1/databases/default/percentiles"
                       f"?a={asterisms[0]}&b={asterisms[-1]}")
        np.testing.assert_allclose(pct[0], api["percentile_a"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(pct[-1], api["percentile_b"], rtol=0, atol=1e-9)
        # the percentile plot shows the API's numbers
        shown = pg.locator("#plot-percentiles").evaluate("d => [d.data[0].x, d.data[0].y]")
        np.testing.assert_allclose(shown[0], api["percentile_a"])
        # histogram bars against /distribution with the same number of bins, median against its
        # quartiles
        for k, a in enumerate(asterisms):
            bars = pg.locator("#histograms .plot").nth(k).evaluate(
                "d => ({y: d.data[0].y, med: d.data.find("
                "t => (t.name || '').startsWith('database median')).x[0]})")
            dist = get_json(server + "/api/v1/databases/default/distribution"
                            f"?asterism={a}&bins={len(bars['y'])}")
            d = dist["distributions"][0]
            pairs = zip(bars["y"], d["histogram"]["counts"], strict=True)
            assert sum(abs(x - y) for x, y in pairs) <= 2
            assert bars["med"] == pytest.approx(d["quartiles_nm"][1], rel=1e-9)
        # stats.js itself against the API: quartiles, the counts of any number of bins, and the
        # Freedman-Diaconis bin count against numpy's
        mod = "import('/js/stats.js')"
        for a in asterisms:
            values = table["total_nm"][f"{a:g}"]
            d = get_json(server + f"/api/v1/databases/default/distribution?asterism={a}")
            got = pg.evaluate(f"""async (v) => {{ const S = await {mod};
              return [0.25, 0.5, 0.75].map(q => S.quantile(v, q)); }}""", values)
            np.testing.assert_allclose(got, d["distributions"][0]["quartiles_nm"], rtol=1e-12)
            for nb in (7, 23, 40):
                api = get_json(server + "/api/v1/databases/default/distribution"
                               f"?asterism={a}&bins={nb}")["distributions"][0]["histogram"]
                counts = pg.evaluate(f"""async ([v, nb]) => {{ const S = await {mod};
                  return Array.from(S.histogram(v, nb).counts); }}""", [values, nb])
                assert len(counts) == nb and sum(counts) == sum(api["counts"])
                assert sum(abs(x - y) for x, y in zip(counts, api["counts"], strict=True)) <= 2
            v = np.sort(np.asarray(values, dtype=float))
            iqr = np.subtract(*np.percentile(v, [75, 25]))
            fd = int(np.clip(np.round((v[-1] - v[0]) / (2 * iqr / np.cbrt(v.size))), 10, 80))
            assert pg.evaluate(f"async (v) => (await {mod}).binCount(v)", values) == fd
        # the browser's mid-rank percentile is the API's one function (percentile_of), ties and
        # NaN included: percentileRanks over a column, percentileOf of one value
        rng = np.random.default_rng(3)
        for col in ([3.0, 1.0, 2.0, 2.0, 5.0, 2.0, 5.0], [4.0, 4.0, 4.0],
                    rng.integers(0, 12, 200).astype(float).tolist(),
                    [2.0, None, 1.0, 2.0, 7.5]):
            c = np.array([np.nan if x is None else x for x in col])
            finite = np.sort(c[np.isfinite(c)])
            got = pg.evaluate(f"""async (v) => {{ const S = await {mod};
              const c = v.map(x => x ?? NaN);
              return [Array.from(S.percentileRanks(c), x => Number.isNaN(x) ? null : x),
                      c.map(x => S.percentileOf(c, x)).map(x => Number.isNaN(x) ? null : x)];
              }}""", col)
            want = percentile_of(finite, c)
            for g in got:
                np.testing.assert_allclose(np.array(g, dtype=float), want, rtol=1e-12)
        assert errors == []
    finally:
        ctx.close()


def test_a_pasted_link_sets_every_part_of_the_state(browser, server, table):  # noqa: ANN001
    pid = table["ids"][7]
    ctx, pg, errors = _open(browser, server, WIDTHS["1280"])
    try:
        # another database, made by a job on the server (the small database, a few seconds)
        req = urllib.request.Request(
            server + "/api/v1/jobs", method="POST", headers={"Content-Type": "application/json"},
            data=json.dumps({"database": "default", "system": {"noise_rad2": 3.0},
                             "asterisms_arcmin": [1.0, 2.0]}).encode())
        with urllib.request.urlopen(req, timeout=30) as r:
            job = json.loads(r.read())
        deadline = time.monotonic() + 240
        while (result := get_json(server + f"/api/v1/jobs/{job['id']}"))["status"] != "done":
            assert result["status"] in ("queued", "running"), result
            assert time.monotonic() < deadline, result
            time.sleep(0.5)
        db = result["result_database"]
        pg.evaluate("(db) => { location.hash = '#db=' + db + '&view=table&units=K'; }", db)
        pg.wait_for_function(f"document.body.dataset.database === '{db}'"
                             " && document.body.dataset.view === 'table'")
        pg.wait_for_selector("#comparison-table tbody tr", state="attached")
        assert pg.locator("#view-table").is_visible()
        assert pg.locator("#units").input_value() == "K"
        assert "Strehl" in pg.locator("#fit-note").inner_text()
        # the database list names it by its system and id
        label = pg.locator(f"#db-select option[value='{db}']").inner_text()
        assert "noise 3 rad²" in label and db[:8] in label
        # then a profile, the density against θ0, and back to the default database
        pg.evaluate("(p) => { location.hash = '#profile=' + p + '&x=theta0&a=2'; }", pid)
        pg.wait_for_function(f"document.body.dataset.selected === '{pid}'"
                             " && document.body.dataset.database === 'default'")
        assert pg.locator("#density-x").input_value() == "theta0"
        assert "θ0" in pg.locator("#plot-density").evaluate("d => d.layout.xaxis.title.text")
        assert pg.locator("#sel-id").inner_text() == pid
        h = pg.evaluate("location.hash")
        assert f"profile={pid}" in h and "x=theta0" in h and "db=" not in h
        assert errors == []
    finally:
        ctx.close()


@pytest.mark.parametrize("width", list(WIDTHS))
def test_screenshots_of_every_view(browser, server, table, width):  # noqa: ANN001
    pid = table["ids"][len(table["ids"]) // 3]
    ctx, pg, errors = _open(browser, server, WIDTHS[width], f"#profile={pid}")
    try:
        SCREENSHOTS.mkdir(parents=True, exist_ok=True)
        for view in VIEWS:
            pg.locator(f".tabs a[data-view='{view}']").click()
            pg.wait_for_function(f"document.body.dataset.view === '{view}'")
            section = pg.locator(f"#view-{view}")
            plot = section.locator(".plot")
            if plot.count():
                pg.wait_for_selector(f"#view-{view} .plot[data-drawn='true']", state="attached",
                                     timeout=240_000)
            pg.wait_for_function(f"!document.querySelector('#view-{view} .card.loading')",
                                 timeout=240_000)
            if view == "distributions":
                pg.wait_for_selector("#plot-explain[data-drawn]", state="attached")
            pg.screenshot(path=str(SCREENSHOTS / f"view-{view}-{width}.png"), full_page=True)
            assert f"view={view}" in pg.evaluate("location.hash") or view == "distributions"
        # the explain card split the selected profile's error
        pg.locator(".tabs a[data-view='distributions']").click()
        rows = pg.locator("#explain-table tbody tr")
        assert rows.count() >= 2 and rows.first.inner_text().startswith("all")
        # Strehl units: the histograms' axis and the selection table follow
        pg.locator("#units").select_option("H")
        pg.wait_for_function("document.querySelector('#histograms .plot')"
                             ".layout.xaxis.title.text.includes('Strehl')")
        assert "Strehl H" in pg.locator("#sel-errors-head").inner_text()
        pg.screenshot(path=str(SCREENSHOTS / f"view-distributions-strehl-{width}.png"),
                      full_page=True)
        assert pg.locator("#errors .error").count() == 0
        assert errors == []
    finally:
        ctx.close()
