"""``tomoscope serve``: the dashboard and the REST API over uvicorn."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "serve",
        help="serve the dashboard at / and the REST API at /api/v1",
        description="Serve the dashboard (/), the REST API (/api/v1) and its docs (/docs). "
        "Options override the TOMOSCOPE_* environment variables.",
    )
    p.add_argument("--db", type=Path, default=None,
                   help="error database (default: the shipped one)")
    p.add_argument("--host", default=None, help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=None, help="port (default 8000; 0: any free port)")
    p.add_argument("--state-dir", type=Path, default=None,
                   help="folder for job results and uploads (default: one per port, "
                   "~/.cache/tomoscope-state/port-<port>; servers given the same folder share "
                   "their jobs and uploads)")
    p.add_argument("--log-level", default="info",
                   choices=["critical", "error", "warning", "info", "debug"])
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import uvicorn
    from pydantic import ValidationError

    from tomoscope.api.app import create_app, server_config
    from tomoscope.api.settings import Settings
    from tomoscope.cli.errors import CLIError

    overrides = {k: v for k, v in {
        "db_path": args.db, "host": args.host, "port": args.port, "state_dir": args.state_dir,
    }.items() if v is not None}
    try:
        settings = Settings(**overrides)
    except ValidationError as exc:
        err = exc.errors()[0]
        raise CLIError(f"{'.'.join(map(str, err['loc']))}: {err['msg']}") from None
    if settings.db_path is not None and not settings.db_path.is_file():
        raise CLIError(f"--db: no such file: {settings.db_path}")
    _claim_state_dir(settings)
    try:
        app = create_app(settings)
    except (OSError, ValueError) as exc:
        # Damaged, foreign or unreadable database files: the store's message names the file.
        raise CLIError(str(exc)) from None
    if not settings.is_loopback and settings.token is None:
        print(f"tomoscope serve: bound to {settings.host} without TOMOSCOPE_TOKEN: jobs and "
              "uploads are refused, reads are open")
    uvicorn.Server(server_config(app, settings, args.log_level)).run()
    return 0


_STATE_LOCKS: list[object] = []  # open lock files, held for the life of the process


def _claim_state_dir(settings: object) -> None:
    """Say so when another live server uses the same state folder (their jobs and uploads are
    then shared, and each would resume the other's jobs at a restart), and where the state of
    versions that had one default folder for every server is."""
    from tomoscope.api.settings import Settings, default_state_root

    assert isinstance(settings, Settings)
    state = settings.resolved_state_dir()
    old = default_state_root()
    if settings.state_dir is None and not state.exists() and any(
            (old / d).is_dir() for d in ("jobs", "uploads", "databases")):
        print(f"tomoscope serve: the state of an earlier version is in {old} (one folder for "
              f"every server); --state-dir {old} keeps using it", file=sys.stderr)
    try:
        import fcntl

        state.mkdir(parents=True, exist_ok=True)
        fh = open(state / "server.lock", "a")  # noqa: SIM115 - held open until exit
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            print(f"tomoscope serve: warning: another tomoscope server uses {state}: the two "
                  "share their jobs and uploads; give each its own --state-dir to keep them "
                  "apart", file=sys.stderr)
        _STATE_LOCKS.append(fh)
    except (ImportError, OSError):
        pass  # no advisory locks here (or the folder cannot be made: create_app says why)
