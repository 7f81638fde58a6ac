"""One self-contained, offline HTML report of every analysis of an error database
(``tomoscope report``).

Tables are plain HTML. Figures are drawn by the dashboard's own figure builders
(``frontend/js/report.js`` and the modules it imports, inlined as ES modules) from the same JSON
answers the REST API gives the dashboard (computed here by the routers' own functions on an
in-memory :class:`~tomoscope.api.registry.DatabaseEntry`, without a server), with the
dashboard's plotly.js bundle inlined: the report and the dashboard cannot draw a figure
differently, and the file opens anywhere without a network. Analyses that need new engine
evaluations (asterism scaling, averaging, compression, the altitude ranges of a profile) run with
the database's own system.
"""

from __future__ import annotations

import html
import json
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tomoscope.analysis.comparison import ComparisonTable, comparison_table
from tomoscope.analysis.correlation import PARAMETERS, error_vs_parameters
from tomoscope.analysis.distribution import error_distribution
from tomoscope.analysis.pairs import similar_pairs
from tomoscope.analysis.percentiles import percentile_shift
from tomoscope.analysis.selection import select_profiles
from tomoscope.api.registry import DatabaseEntry
from tomoscope.api.routers import analyses, insight, studies
from tomoscope.api.routers.databases import comparisons_bytes
from tomoscope.serialize import to_json

_LABELS = {"r0_m": "r0 (m)", "theta0_arcsec": "θ0 (arcsec)", "heff_m": "h̄ (m)",
           "gl_fraction": "ground-layer fraction (< 1 km)"}

FRONTEND = Path(__file__).resolve().parents[1] / "frontend"
"""The dashboard (the package's link to the top-level frontend/)."""
_IMPORT = re.compile(r'from\s+"\./([\w-]+\.js)"')
"""A module's relative import, as the report's boot script rewrites it."""
FIG_W, FIG_H = 1040, 420
"""Size of a figure as its builder lays it out (px); the title and key are added around it."""
REFERENCE_PROFILES = ("eso35-median", "category-good", "category-high", "category-low",
                      "category-all")
"""The reference profiles of the scaling figure, as on the dashboard."""


@dataclass
class ReportOptions:
    """What the report computes beyond the stored table.

    ``engine``: run the analyses that need new evaluations (scaling, averaging, compression,
    the altitude ranges of a representative profile); ``compression_sample``: profiles in the
    compression sweep (0 leaves it out); ``compression_layers``: its N values; ``seed`` for every
    random choice.
    """

    engine: bool = True
    compression_sample: int = 20
    compression_layers: Sequence[int] = (1, 2, 3, 5, 10, 20, 50)
    selection_percentiles: Sequence[float] = (10.0, 50.0, 90.0)
    seed: int = 0


def plotly_js() -> str:
    """The dashboard's plotly.js bundle (``frontend/vendor``), inlined in the report."""
    return (FRONTEND / "vendor" / "plotly-tomoscope.min.js").read_text("utf-8")


@cache
def report_modules() -> tuple[str, ...]:
    """The dashboard's ES modules the report inlines: ``report.js`` and what it imports, read
    from their import lines, each after those it imports."""
    order: list[str] = []

    def visit(name: str, path: tuple[str, ...]) -> None:
        if name in path:
            raise ValueError(f"frontend/js/{name}: circular import through {' -> '.join(path)}")
        if name in order:
            return
        for dep in _IMPORT.findall((FRONTEND / "js" / name).read_text("utf-8")):
            visit(dep, (*path, name))
        order.append(name)

    visit("report.js", ())
    return tuple(order)


def frontend_modules() -> dict[str, str]:
    """The sources of the dashboard's figure builders and what they import."""
    return {name: (FRONTEND / "js" / name).read_text("utf-8") for name in report_modules()}


# The page's one module script: the inlined modules loaded from blob URLs, each module's relative
# imports rewritten to the blobs of those loaded before it; report.js then draws every figure.
_BOOT = """
const src = JSON.parse(document.getElementById("tomoscope-modules").textContent);
const url = {};
for (const name of %(modules)s) {
  const code = src[name].replace(/from\\s+"\\.\\/([\\w-]+\\.js)"/g,
    (m, dep) => `from "${url[dep]}"`);
  url[name] = URL.createObjectURL(new Blob([code], { type: "text/javascript" }));
}
await import(url["report.js"]);
"""


class _Doc:
    def __init__(self) -> None:
        self.parts: list[str] = []
        self.figures: list[dict[str, Any]] = []

    def h(self, level: int, text: str) -> None:
        self.parts.append(f"<h{level}>{html.escape(text)}</h{level}>")

    def p(self, text: str) -> None:
        self.parts.append(f"<p>{html.escape(text)}</p>")

    def table(self, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
        def cell(v: Any) -> str:
            if isinstance(v, (float, np.floating)):
                return "" if not np.isfinite(v) else f"{v:.4g}"
            return html.escape(str(v))

        head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
        body = "".join("<tr>" + "".join(f"<td>{cell(v)}</td>" for v in r) + "</tr>"
                       for r in rows)
        self.parts.append(f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")

    def figure(self, builder: str, title: str, **args: Any) -> None:
        """A figure drawn in the page by the dashboard's builder ``builder`` from ``args``."""
        fid = f"fig{len(self.figures) + 1}"
        self.figures.append({"id": fid, "builder": builder, "title": title, **args})
        self.parts.append(f'<div id="{fid}" class="fig" data-builder="{builder}"></div>')

    def render(self, title: str, data: dict[str, Any]) -> str:
        css = ("body{font-family:sans-serif;max-width:1100px;margin:auto;padding:1em;}"
               "table{border-collapse:collapse;margin:0.5em 0;font-size:0.9em}"
               "td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}"
               "th{background:#f2f2f2}.fig{margin:0.8em 0}")

        def inline_json(obj: Any) -> str:
            # the answers are mostly JSON-native already: the C encoder takes them as they are
            # and hands only numpy values and dataclasses to to_json; a NaN anywhere (or a key
            # that is not a string) makes the whole go through to_json, which turns it to null
            try:
                text = json.dumps(obj, allow_nan=False, default=to_json)
            except (ValueError, TypeError):
                text = json.dumps(to_json(obj), allow_nan=False)
            return text.replace("</", "<\\/")  # keep "</script>" out of the inline script

        boot = _BOOT % {"modules": json.dumps(list(report_modules()))}
        return ("<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
                f"<title>{html.escape(title)}</title><style>{css}</style></head><body>"
                # in the body: the bundle adds its style sheet to the document when it loads
                f"<script>{plotly_js()}</script>"
                + "\n".join(self.parts)
                + '<script type="application/json" id="tomoscope-modules">'
                + inline_json(frontend_modules()) + "</script>"
                + '<script type="application/json" id="tomoscope-data">'
                + inline_json({**data, "figures": self.figures,
                               "size": {"width": FIG_W, "height": FIG_H}}) + "</script>"
                + f'<script type="module">{boot}</script>'
                + "</body></html>\n")


def _comparison_section(doc: _Doc, t: ComparisonTable) -> None:
    doc.h(2, "Comparison table")
    doc.p("Database rows and groups: Q1 / median / Q3 of the error; single profiles: their "
          "error and its percentile in the database (Farley et al. 2019, Table 2).")
    header = ["profile", "kind"] + [f"{a:g}′ (nm)" for a in t.asterisms_arcmin]
    rows = []
    for r in t.rows:
        vals = []
        for i in range(t.asterisms_arcmin.size):
            if r.kind in ("database", "group"):
                vals.append(f"{r.q1_nm[i]:.1f} / {r.median_nm[i]:.1f} / {r.q3_nm[i]:.1f}")
            else:
                vals.append(f"{r.median_nm[i]:.1f} (p{r.percentile[i]:.0f})")
        rows.append([r.name, r.kind, *vals])
    doc.table(header, rows)


def _api_entry(db: Any) -> DatabaseEntry:
    """The database as the REST API serves it: the report's figures get the API's own answers."""
    return DatabaseEntry(id="report", name="report", source="default", db=db)


def _dump(model: Any) -> Any:
    return model.model_dump(mode="json")


def build_report(
    db: Any,
    options: ReportOptions | None = None,
    log: Callable[[str], None] | None = None,
) -> str:
    """The HTML report of an ``ErrorDatabase`` as one string.

    ``log`` receives one line per analysis with its wall time.
    """
    opt = options or ReportOptions()
    say = log or (lambda _m: None)
    ast = np.asarray(db.asterisms_arcmin, dtype=float)
    errors: NDArray[np.float64] = np.asarray(db.errors.total_nm, dtype=float)
    params = db.parameters
    ids = [str(i) for i in db.profiles.ids]
    h = np.asarray(db.profiles.heights_m, dtype=float)
    entry = _api_entry(db)
    doc = _Doc()

    def timed(name: str, fn: Callable[[], Any]) -> Any:
        t0 = time.perf_counter()
        out = fn()
        say(f"{name}: {time.perf_counter() - t0:.2f} s")
        return out

    doc.h(1, "tomoscope report")
    doc.p(f"{len(ids)} profiles on {h.size} altitudes; asterism diameters "
          f"{', '.join(f'{a:g}' for a in ast)} arcmin; engine {db.engine_version}. Every error "
          "is the tomographic error of the model (WFS-noise propagation included); the fitting, "
          "aliasing and temporal (servo-lag) terms of an AO error budget are not in it.")
    sysd = db.system.to_dict()
    doc.table(["system parameter", "value"], [[k, v] for k, v in sysd.items()])
    mid = len(ast) // 2
    subtitle = (f"{db.system.n_lgs} guide stars · noise {db.system.noise_rad2:g} rad² · "
                f"D {db.system.telescope_diameter_m:g} m · {len(ids)} profiles")

    table = timed("comparison table", lambda: comparison_table(errors, ast, db.comparisons))
    _comparison_section(doc, table)

    # 1. distributions ------------------------------------------------------------------
    dists = timed("distributions", lambda: error_distribution(errors, ast, bins=60,
                                                              seed=opt.seed))
    api_dist = timed("distribution (API)", lambda: _dump(analyses.distribution(
        entry, asterism=None, bins=40, kind="total")))["distributions"]
    doc.h(2, "Distribution of the tomographic error")
    doc.table(["asterism", "Q1 (nm)", "median (nm)", "Q3 (nm)", "median 95 % CI",
               "log-normal μ", "σ", "KS statistic"],
              [[f"{d.asterism_arcmin:g}′", d.quartiles_nm[0], d.quartiles_nm[1],
                d.quartiles_nm[2],
                f"{d.quartile_ci_nm[1, 0]:.1f}-{d.quartile_ci_nm[1, 1]:.1f}",
                d.lognormal.mu, d.lognormal.sigma, d.lognormal.ks_statistic] for d in dists])
    for i, a in enumerate(ast):
        doc.figure("histogram", f"Total tomographic error at Θ = {a:g}′", k=i,
                   fit=api_dist[i]["lognormal"])
    doc.figure("cumulative", "Cumulative distribution of the error",
               fits=[d["lognormal"] for d in api_dist])

    # 3. percentile vs percentile ---------------------------------------------------------
    if ast.size >= 2:
        ps = timed("percentile shift",
                   lambda: percentile_shift(errors, ast, ast[0], ast[-1], 10, ids))
        doc.h(2, f"Percentile at {ast[0]:g}′ against {ast[-1]:g}′")
        doc.p(f"Spearman ρ = {ps.spearman_rho:.3f}. The profiles that change rank most:")
        doc.table(["id", f"pct at {ast[0]:g}′", f"pct at {ast[-1]:g}′", "shift"],
                  [[ids[k], ps.percentile_a[k], ps.percentile_b[k], ps.shift[k]]
                   for k in ps.movers])
        shift = _dump(analyses.percentiles(entry, a=float(ast[0]), b=float(ast[-1]), n_named=5))
        doc.figure("percentiles", f"Percentile shift: Θ = {ast[0]:g}′ against {ast[-1]:g}′",
                   shift=shift)

    # 4. error vs parameters --------------------------------------------------------------
    doc.h(2, "Error against integrated parameters")
    corr_rows = []
    for a in ast:
        t0 = time.perf_counter()
        res = error_vs_parameters(errors[:, list(ast).index(a)], params, PARAMETERS, float(a),
                                  bins=50)
        say(f"correlations {a:g}': {time.perf_counter() - t0:.2f} s")
        for c in res.correlations:
            corr_rows.append([f"{a:g}′", _LABELS[c.parameter], c.pearson_r, c.spearman_rho])
    bins = max(12, min(64, round(np.sqrt(len(ids)) / 1.6)))  # as the dashboard asks
    for x, name in (("r0", "r0"), ("theta0", "θ0")):
        dens = _dump(analyses.density(entry, asterism=float(ast[mid]),
                                      x="r0_m" if x == "r0" else "theta0_arcsec", bins=bins,
                                      log_x=False))
        doc.figure("density", f"Error against {name} at Θ = {ast[mid]:g}′", k=mid, x=x,
                   density=dens["density"])
    doc.table(["asterism", "parameter", "Pearson r", "Spearman ρ"], corr_rows)

    # 6. selection ------------------------------------------------------------------------
    doc.h(2, "Representative profiles")
    doc.p("The single profiles nearest to the same percentile of error, r0 and θ0 together "
          "(distance in percentile points, weights 1).")
    sel_rows = []
    r0 = params["r0_m"].to_numpy(float)
    th = params["theta0_arcsec"].to_numpy(float)
    chosen: list[int] = []
    for q in opt.selection_percentiles:
        sels = select_profiles(errors, r0, th, ast, {"error": q, "r0": 100 - q, "theta0": 100 - q},
                               n=3, ids=ids)
        for s in sels:
            for m in range(s.index.size):
                sel_rows.append([f"{q:g} %", f"{s.asterisms_arcmin[0]:g}′", s.ids[m] if s.ids
                                 else s.index[m], s.values["error"][m], s.values["r0"][m],
                                 s.values["theta0"][m], s.percentiles["error"][m],
                                 s.distance[m]])
            if s.asterisms_arcmin[0] == ast[mid]:
                chosen.append(int(s.index[0]))
    doc.p("A high error percentile goes with a low r0 and θ0 percentile (strong, high "
          "turbulence), so the r0 and θ0 targets are 100 minus the error target.")
    doc.table(["target", "asterism", "id", "error (nm)", "r0 (m)", "θ0 (″)", "error pct",
               "distance"], sel_rows)

    # 8. pairs ------------------------------------------------------------------------------
    pairs = timed("pairs", lambda: similar_pairs(r0, th, errors[:, -1], 0.02, 0.02, 10, ids=ids))
    doc.h(2, f"Pairs with r0 and θ0 within 2 % and the largest error difference ({ast[-1]:g}′)")
    doc.p(f"{pairs.n_similar} similar pairs found.")
    doc.table(["id A", "id B", "error A (nm)", "error B (nm)", "r0 A", "r0 B", "θ0 A", "θ0 B"],
              [[ids[a], ids[b], pairs.error_i_nm[k], pairs.error_j_nm[k], pairs.r0_i_m[k],
                pairs.r0_j_m[k], pairs.theta0_i_arcsec[k], pairs.theta0_j_arcsec[k]]
               for k, (a, b) in enumerate(zip(pairs.i, pairs.j, strict=True))])
    if pairs.i.size:
        api_pairs = _dump(analyses.pairs(entry, asterism=float(ast[-1]), r0_rtol=0.02,
                                         theta0_rtol=0.02, n_pairs=10))
        doc.figure("pairs", f"Pairs of nearly equal r0 and θ0 with different errors "
                   f"(Θ = {ast[-1]:g}′)", pairs=api_pairs, asterism=float(ast[-1]))

    data = {"table": json.loads(entry.table_bytes(False)),
            "comparisons": json.loads(comparisons_bytes(entry)[0]), "subtitle": subtitle}
    if not opt.engine:
        doc.p("Scaling, averaging and compression were not computed (engine analyses off).")
        return doc.render("tomoscope report", data)

    # 2. scaling ----------------------------------------------------------------------------
    if chosen:
        known = {c.name for c in db.comparisons}
        targets = ([(ids[c], ids[c], "profile") for c in dict.fromkeys(chosen)]
                   + [(n, n, next(c.kind for c in db.comparisons if c.name == n))
                      for n in REFERENCE_PROFILES if n in known])[:studies.MAX_SCALING_IDS]
        raw = timed("scaling", lambda: studies._scaling(entry, targets))
        fit = insight.paper_fit(entry, raw, 0.0, 4.0)
        doc.h(2, "Scaling with asterism diameter")
        doc.p("σ² = α Θ^β + σ0² fitted the paper's way (σ0² = σ²(Θ = 0), α and β by least squares "
              "in nm² over 0 … 4′) for the representative profiles picked at "
              f"{ast[mid]:g}′ and the reference profiles; a fit is said to fail when its largest "
              f"misfit exceeds {100 * fit.tolerance:g} % of σ² at 4′.")
        doc.table(["profile", "α (nm² / arcmin^β)", "β", "σ0² (nm²)", "largest misfit",
                   "fails"],
                  [[it.name, it.alpha, it.beta, it.sigma0_nm2, it.misfit, it.fails]
                   for it in fit.items])
        quartiles = {"asterisms": ast.tolist(),
                     "q": [d["quartiles_nm"] for d in api_dist]}
        doc.figure("scaling", "Error against asterism diameter", fit=_dump(fit),
                   selected=ids[chosen[0]], quartiles=quartiles)

    # 5. averaging ------------------------------------------------------------------------
    av = timed("averaging", lambda: studies._averaging(entry, mid, min(50, len(ids))))
    doc.h(2, f"Averaging study ({ast[mid]:g}′)")
    doc.p(f"The {len(av.n)} profiles nearest to the joint medians of r0, θ0 and error, averaged "
          f"cumulatively. With all {len(av.n)}: mean profile {av.mean.total_nm[-1]:.1f} nm, "
          f"normalised median profile {av.median.total_nm[-1]:.1f} nm, against a median of "
          f"{av.member_median_error_nm[-1]:.1f} nm for the profiles themselves.")
    doc.figure("averaging", f"Averaging the profiles nearest the medians (Θ = {ast[mid]:g}′)",
               averaging=_dump(av))

    # 7. compression ----------------------------------------------------------------------
    if opt.compression_sample > 0:
        ns = sorted({int(n) for n in opt.compression_layers if 1 <= n <= h.size}) or [1]
        pid = ids[chosen[0]] if chosen else None
        cs = timed("compression", lambda: studies._compression(
            entry, float(ast[mid]), ns, min(opt.compression_sample, len(ids)), opt.seed,
            "equal-height", pid))
        doc.h(2, "Equivalent-layer compression")
        doc.p(f"{cs.sample_size} profiles (seeded random sample of {cs.n_database}) "
              f"compressed to N equal-height equivalent layers (r0 and θ0 kept exact), and the "
              f"representative profile {pid} compressed the same way; {cs.elapsed_s:.1f} s.")
        doc.figure("compression", f"Error against the number of equivalent layers "
                   f"(Θ = {ast[mid]:g}′)", compression=_dump(cs))
        doc.table(["N"] + [f"{q} % (nm)" for q in cs.percentiles_nm],
                  [[int(nv)] + [cs.percentiles_nm[q][k] for q in cs.percentiles_nm]
                   for k, nv in enumerate(cs.n_layers)])

    # the altitude ranges of the median representative profile ----------------------------
    if chosen:
        ex = timed("altitude ranges", lambda: insight._explain(entry, chosen[0]))
        doc.h(2, f"What each altitude range costs profile {ids[chosen[0]]}")
        doc.p("σ² of the full profile minus σ² with the range removed (the reconstructor knows "
              "the profile that is left), as a share of σ²; tomography couples the layers, so "
              "the costs need not add up to 100 %.")
        doc.figure("explain", f"What each altitude range costs profile {ids[chosen[0]]}",
                   explain=_dump(ex))
    return doc.render("tomoscope report", data)
