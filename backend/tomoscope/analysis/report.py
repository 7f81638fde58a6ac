"""One self-contained, offline HTML report of every analysis of an error database.

Tables are plain HTML; figures are plotly.js charts whose data are embedded as JSON, with
plotly.js itself inlined from the plotly wheel (``plotly/package_data/plotly.min.js``), so the
file opens anywhere without a network. Analyses that need new engine evaluations (asterism
scaling, averaging, compression) run with the database's own system.
"""

from __future__ import annotations

import html
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import resources
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tomoscope.analysis._engine import Evaluator, engine_evaluator
from tomoscope.analysis._serialize import to_json
from tomoscope.analysis.averaging import averaging_study
from tomoscope.analysis.comparison import ComparisonTable, comparison_table
from tomoscope.analysis.compression import compression_sweep
from tomoscope.analysis.correlation import PARAMETERS, error_vs_parameters
from tomoscope.analysis.distribution import error_distribution
from tomoscope.analysis.pairs import similar_pairs
from tomoscope.analysis.percentiles import percentile_shift
from tomoscope.analysis.scaling import asterism_scaling
from tomoscope.analysis.selection import select_profiles

_LABELS = {"r0_m": "r0 (m)", "theta0_arcsec": "θ0 (arcsec)", "heff_m": "h̄ (m)",
           "gl_fraction": "ground-layer fraction (< 1 km)"}
_COLOURS = {"eso35": "#d62728", "category": "#2ca02c", "cluster-mean": "#9467bd",
            "cluster-medoid": "#8c564b"}


@dataclass
class ReportOptions:
    """What the report computes beyond the stored table.

    ``engine``: run the analyses that need new evaluations (scaling, averaging, compression);
    ``compression_sample``: profiles in the compression sweep (0 leaves it out);
    ``compression_layers``: its N values; ``seed`` for every random choice.
    """

    engine: bool = True
    compression_sample: int = 20
    compression_layers: Sequence[int] = (1, 2, 3, 5, 10, 20, 50)
    selection_percentiles: Sequence[float] = (10.0, 50.0, 90.0)
    seed: int = 0


def plotly_js() -> str:
    """The plotly.js bundle shipped in the plotly wheel."""
    return (resources.files("plotly") / "package_data" / "plotly.min.js").read_text("utf-8")


class _Doc:
    def __init__(self) -> None:
        self.parts: list[str] = []
        self.n_fig = 0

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

    def figure(self, data: list[dict[str, Any]], layout: dict[str, Any]) -> None:
        self.n_fig += 1
        fid = f"fig{self.n_fig}"
        spec = json.dumps({"data": to_json(data), "layout": to_json(layout)}, allow_nan=False)
        spec = spec.replace("</", "<\\/")  # keep "</script>" out of the inline script
        self.parts.append(
            f'<div id="{fid}" class="fig"></div><script>(function(){{var s={spec};'
            f'Plotly.newPlot("{fid}", s.data, s.layout, {{responsive: true}});}})();</script>')

    def render(self, title: str) -> str:
        css = ("body{font-family:sans-serif;max-width:1100px;margin:auto;padding:1em;}"
               "table{border-collapse:collapse;margin:0.5em 0;font-size:0.9em}"
               "td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}"
               "th{background:#f2f2f2}.fig{height:420px}")
        return ("<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
                f"<title>{html.escape(title)}</title><style>{css}</style>"
                f"<script>{plotly_js()}</script></head><body>"
                + "\n".join(self.parts) + "</body></html>\n")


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


def build_report(
    db: Any,
    options: ReportOptions | None = None,
    evaluate: Evaluator | None = None,
    log: Callable[[str], None] | None = None,
) -> str:
    """The HTML report of an ``ErrorDatabase`` as one string.

    ``evaluate`` overrides the engine (default: the Fourier engine with ``db.system``); ``log``
    receives one line per analysis with its wall time.
    """
    opt = options or ReportOptions()
    say = log or (lambda _m: None)
    ev = evaluate or engine_evaluator(db.system)
    ast = np.asarray(db.asterisms_arcmin, dtype=float)
    errors: NDArray[np.float64] = np.asarray(db.errors.total_nm, dtype=float)
    params = db.parameters
    ids = [str(i) for i in db.profiles.ids]
    h = np.asarray(db.profiles.heights_m, dtype=float)
    j = np.asarray(db.profiles.cn2dh, dtype=float)
    doc = _Doc()

    def timed(name: str, fn: Callable[[], Any]) -> Any:
        t0 = time.perf_counter()
        out = fn()
        say(f"{name}: {time.perf_counter() - t0:.2f} s")
        return out

    doc.h(1, "tomoscope report")
    doc.p(f"{len(ids)} profiles on {h.size} altitudes; asterism diameters "
          f"{', '.join(f'{a:g}' for a in ast)} arcmin; engine {db.engine_version}.")
    sysd = db.system.to_dict()
    doc.table(["system parameter", "value"], [[k, v] for k, v in sysd.items()])

    table = timed("comparison table", lambda: comparison_table(errors, ast, db.comparisons))
    _comparison_section(doc, table)

    # 1. distributions ------------------------------------------------------------------
    dists = timed("distributions", lambda: error_distribution(errors, ast, bins=60,
                                                              seed=opt.seed))
    doc.h(2, "Distribution of the tomographic error")
    doc.table(["asterism", "Q1 (nm)", "median (nm)", "Q3 (nm)", "median 95 % CI",
               "log-normal μ", "σ", "KS statistic"],
              [[f"{d.asterism_arcmin:g}′", d.quartiles_nm[0], d.quartiles_nm[1],
                d.quartiles_nm[2],
                f"{d.quartile_ci_nm[1, 0]:.1f}-{d.quartile_ci_nm[1, 1]:.1f}",
                d.lognormal.mu, d.lognormal.sigma, d.lognormal.ks_statistic] for d in dists])
    for i, d in enumerate(dists):
        hist = d.histogram
        centres = 0.5 * (hist.edges[1:] + hist.edges[:-1])
        data: list[dict[str, Any]] = [
            {"type": "bar", "x": centres, "y": hist.density, "name": "database",
             "marker": {"color": "#1f77b4"}, "opacity": 0.6},
            {"type": "scatter", "x": centres, "y": hist.lognormal_density, "mode": "lines",
             "name": "log-normal fit"},
        ]
        top = float(np.max(hist.density)) if hist.density.size else 1.0
        for c in db.comparisons:
            col = np.flatnonzero(np.isclose(c.errors.asterisms_arcmin, ast[i]))
            if col.size == 0:
                continue
            v = float(np.asarray(c.errors.total_nm).reshape(-1)[col[0]])
            data.append({"type": "scatter", "x": [v, v], "y": [0, top], "mode": "lines",
                         "name": c.name, "line": {"color": _COLOURS.get(c.kind, "#7f7f7f"),
                                                  "width": 1},
                         "legendgroup": c.kind, "showlegend": False,
                         "hovertext": c.name})
        doc.figure(data, {"title": f"Θ = {ast[i]:g}′ (vertical lines: comparison profiles)",
                          "xaxis": {"title": "tomographic error (nm)"},
                          "yaxis": {"title": "density (1/nm)"}, "bargap": 0})

    # 3. percentile vs percentile ---------------------------------------------------------
    if ast.size >= 2:
        ps = timed("percentile shift",
                   lambda: percentile_shift(errors, ast, ast[0], ast[-1], 10, ids))
        doc.h(2, f"Percentile at {ast[0]:g}′ against {ast[-1]:g}′")
        doc.p(f"Spearman ρ = {ps.spearman_rho:.3f}. The profiles that change rank most:")
        doc.table(["id", f"pct at {ast[0]:g}′", f"pct at {ast[-1]:g}′", "shift"],
                  [[ids[k], ps.percentile_a[k], ps.percentile_b[k], ps.shift[k]]
                   for k in ps.movers])
        doc.figure([{"type": "scattergl", "x": ps.percentile_a, "y": ps.percentile_b,
                     "mode": "markers", "marker": {"size": 3, "opacity": 0.4},
                     "text": ids, "name": "profiles"}],
                   {"xaxis": {"title": f"percentile at {ast[0]:g}′"},
                    "yaxis": {"title": f"percentile at {ast[-1]:g}′"}})

    # 4. error vs parameters --------------------------------------------------------------
    doc.h(2, "Error against integrated parameters")
    corr_rows = []
    for i, a in enumerate(ast):
        t0 = time.perf_counter()
        res = error_vs_parameters(errors[:, i], params, PARAMETERS, float(a), bins=50)
        say(f"correlations {a:g}': {time.perf_counter() - t0:.2f} s")
        for c in res.correlations:
            corr_rows.append([f"{a:g}′", _LABELS[c.parameter], c.pearson_r, c.spearman_rho])
        if i == ast.size - 1 or a == 2.0:
            d0 = res.densities[0]
            xc = 0.5 * (d0.x_edges[1:] + d0.x_edges[:-1])
            yc = 0.5 * (d0.y_edges_nm[1:] + d0.y_edges_nm[:-1])
            levels = sorted(d0.levels.values())
            doc.figure([
                {"type": "heatmap", "x": xc, "y": yc, "z": d0.density.T,
                 "colorscale": "Greys", "showscale": False},
                {"type": "contour", "x": xc, "y": yc, "z": d0.density.T,
                 "contours": {"coloring": "none", "start": levels[0], "end": levels[-1],
                              "size": (levels[-1] - levels[0]) / 2 or 1},
                 "line": {"color": "#d62728"}, "showscale": False,
                 "name": "75/50/25 % highest-density contours"},
            ], {"title": f"error against r0 at {a:g}′ (contours enclose 75, 50, 25 % of the "
                         f"profiles; medians r0 {d0.x_median:.3f} m, error "
                         f"{d0.y_median_nm:.1f} nm)",
                "xaxis": {"title": "r0 (m)"}, "yaxis": {"title": "tomographic error (nm)"}})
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
            if s.asterisms_arcmin[0] == ast[len(ast) // 2]:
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

    if not opt.engine:
        doc.p("Scaling, averaging and compression were not computed (engine analyses off).")
        return doc.render("tomoscope report")

    # 2. scaling ----------------------------------------------------------------------------
    if chosen:
        fit = timed("scaling", lambda: asterism_scaling(h, j[chosen], evaluate=ev))
        doc.h(2, "Scaling with asterism diameter")
        doc.p("σ² = α Θ^β + σ0² fitted to errors at 0 … 4′ for the representative profiles "
              f"picked at {ast[len(ast) // 2]:g}′; a fit is flagged when a residual exceeds "
              f"{100 * fit.threshold:g} %.")
        doc.table(["id", "α (nm² / arcmin^β)", "β", "σ0 (nm)", "max |residual|", "flag"],
                  [[ids[c], fit.alpha[k], fit.beta[k], fit.sigma0_nm[k],
                    fit.max_abs_residual[k], bool(fit.flag[k])] for k, c in enumerate(chosen)])
        tt = np.linspace(0, fit.diameters_arcmin.max(), 81)
        model = fit.model_nm(tt)
        data = []
        for k, c in enumerate(chosen):
            data.append({"type": "scatter", "x": fit.diameters_arcmin, "y": fit.errors_nm[k],
                         "mode": "markers", "name": ids[c]})
            data.append({"type": "scatter", "x": tt, "y": model[k], "mode": "lines",
                         "name": f"fit {ids[c]}", "showlegend": False})
        doc.figure(data, {"xaxis": {"title": "asterism diameter (arcmin)"},
                          "yaxis": {"title": "tomographic error (nm)"}})

    # 5. averaging ------------------------------------------------------------------------
    mid = len(ast) // 2
    av = timed("averaging", lambda: averaging_study(h, j, errors[:, mid], float(ast[mid]),
                                                    r0, th, 50, evaluate=ev, ids=ids))
    doc.h(2, f"Averaging study ({ast[mid]:g}′)")
    n = av.n
    doc.p(f"The {n.size} profiles nearest to the joint medians of r0, θ0 and error, averaged "
          f"cumulatively. With all {n.size}: mean profile "
          f"{av.stats['mean']['error_nm'][-1]:.1f} nm, normalised median profile "
          f"{av.stats['median']['error_nm'][-1]:.1f} nm, against a median of "
          f"{av.member_median_error_nm[-1]:.1f} nm for the profiles themselves.")
    doc.figure([
        {"type": "scatter", "x": n, "y": av.stats["mean"]["error_nm"], "name": "mean profile"},
        {"type": "scatter", "x": n, "y": av.stats["median"]["error_nm"],
         "name": "normalised median profile"},
        {"type": "scatter", "x": n, "y": av.member_median_error_nm,
         "name": "median of the members' errors", "line": {"dash": "dot"}},
    ], {"xaxis": {"title": "N profiles averaged"}, "yaxis": {"title": "tomographic error (nm)"}})
    doc.table(["N", "r0 mean (m)", "θ0 mean (″)", "GL mean", "error mean (nm)",
               "r0 median (m)", "θ0 median (″)", "GL median", "error median (nm)"],
              [[int(m), av.stats["mean"]["r0_m"][m - 1], av.stats["mean"]["theta0_arcsec"][m - 1],
                av.stats["mean"]["gl_fraction"][m - 1], av.stats["mean"]["error_nm"][m - 1],
                av.stats["median"]["r0_m"][m - 1],
                av.stats["median"]["theta0_arcsec"][m - 1],
                av.stats["median"]["gl_fraction"][m - 1], av.stats["median"]["error_nm"][m - 1]]
               for m in (1, 2, 5, 10, 20, 50) if m <= n.size])

    # 7. compression ----------------------------------------------------------------------
    if opt.compression_sample > 0:
        cs = timed("compression", lambda: compression_sweep(
            h, j, ast, opt.compression_layers, opt.compression_sample, opt.seed, evaluate=ev))
        doc.h(2, "Equivalent-layer compression")
        doc.p(f"{cs.sample_index.size} profiles (seeded random sample of {cs.n_database}) "
              f"compressed to N equal-height equivalent layers (r0 and θ0 kept exact); "
              f"{cs.elapsed_s:.1f} s.")
        data = []
        for a_i, a in enumerate(ast):
            for q_i, q in enumerate(cs.percentiles):
                data.append({"type": "scatter", "x": cs.n_layers,
                             "y": cs.ratio_percentiles[:, q_i, a_i],
                             "name": f"{a:g}′ {q:g} %", "legendgroup": f"{a:g}",
                             "line": {"dash": "solid" if q == 50 else "dot"}})
        doc.figure(data, {"xaxis": {"title": "N equivalent layers", "type": "log"},
                          "yaxis": {"title": "error(N) / error(full profile)"}})
        doc.table(["N"] + [f"{a:g}′ median ratio" for a in ast],
                  [[int(nv)] + [cs.ratio_percentiles[k, 1, a_i] for a_i in range(ast.size)]
                   for k, nv in enumerate(cs.n_layers)])
    return doc.render("tomoscope report")
