"""Draw one night of the default database as Stereo-SCIDAR papers show a night: Cn² dh against
time and altitude on a logarithmic colour scale (needs matplotlib: pip install tomoscope[figures]).

    python tools/night_figure.py [--db data/default.npz] [--night YYYY-MM-DD] [--out PNG]

Without --night, the longest night of the database is drawn.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    from tomoscope.atomic import atomic_write
    from tomoscope.database.store import default_database_path, load_database

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", default=None, help="database (default: the shipped one)")
    ap.add_argument("--night", default=None, help="night label (default: the longest night)")
    ap.add_argument("--out", default="docs/night.png", help="output PNG (default %(default)s)")
    args = ap.parse_args(argv)
    db = load_database(Path(args.db) if args.db else default_database_path())
    ps = db.profiles
    nights = ps.meta["night"].to_numpy()
    night = args.night or str(ps.meta["night"].value_counts().idxmax())
    rows = np.flatnonzero(nights == night)
    if rows.size == 0:
        print(f"--night: {night} is not in the database", file=sys.stderr)
        return 2
    times = ps.meta["time"].str.rstrip("Z").to_numpy()[rows].astype("datetime64[s]")
    hours = (times - times[0]).astype(float) / 3600.0
    j = ps.cn2dh[rows]
    h_km = ps.heights_m / 1000.0
    dh = float(np.diff(ps.heights_m).mean())
    fig, ax = plt.subplots(figsize=(9, 4.5), dpi=110)
    step = np.median(np.diff(hours))
    t_edges = np.concatenate([hours - step / 2, [hours[-1] + step / 2]])
    h_edges = np.concatenate([h_km - dh / 2000.0, [h_km[-1] + dh / 2000.0]])
    h_edges[0] = max(h_edges[0], 0.0)
    positive = j[j > 0]
    norm = LogNorm(vmin=np.percentile(positive, 5), vmax=positive.max())
    mesh = ax.pcolormesh(t_edges, h_edges, np.where(j > 0, j, np.nan).T, norm=norm,
                         cmap="viridis", shading="flat")
    fig.colorbar(mesh, ax=ax, label=r"$C_n^2\,\mathrm{d}h$ per 250 m bin [m$^{1/3}$]")
    start = str(times[0])[:16].replace("T", " ")
    ax.set_xlabel(f"time since the first profile [h] (first profile {start} UTC)")
    ax.set_ylabel("altitude above the telescope [km]")
    ax.set_title(f"Default database, night {night}: {rows.size} profiles "
                 f"({ps.meta['source'].iloc[rows[0]]})")
    fig.tight_layout()
    with atomic_write(args.out) as fh:
        fig.savefig(fh, format="png")
    print(f"wrote {args.out}: night {night}, {rows.size} profiles", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
