"""Dependency aliases shared by the routers (FastAPI full-stack template style)."""

from __future__ import annotations

import hmac
from typing import Annotated, Any

from fastapi import Depends, HTTPException, Path, Request

from tomoscope.api.jobs import EnginePool, JobManager
from tomoscope.api.registry import DatabaseEntry, DatabaseRegistry
from tomoscope.api.settings import Settings
from tomoscope.database.model import asterism_index

DB_ID_PATTERN = r"^[A-Za-z0-9_-]{1,64}$"


def get_settings(request: Request) -> Settings:
    return request.app.state.settings  # type: ignore[no-any-return]


def get_registry(request: Request) -> DatabaseRegistry:
    return request.app.state.registry  # type: ignore[no-any-return]


def get_jobs(request: Request) -> JobManager:
    return request.app.state.jobs  # type: ignore[no-any-return]


def get_engine_pool(request: Request) -> EnginePool:
    return request.app.state.engine_pool  # type: ignore[no-any-return]


SettingsDep = Annotated[Settings, Depends(get_settings)]
RegistryDep = Annotated[DatabaseRegistry, Depends(get_registry)]
JobsDep = Annotated[JobManager, Depends(get_jobs)]
EnginePoolDep = Annotated[EnginePool, Depends(get_engine_pool)]


def get_entry(
    registry: RegistryDep,
    db: Annotated[str, Path(pattern=DB_ID_PATTERN, description="Database id ('default', ...).")],
) -> DatabaseEntry:
    entry = registry.get(db)
    if entry is None:
        raise HTTPException(404, f"unknown database {db!r}")
    return entry


EntryDep = Annotated[DatabaseEntry, Depends(get_entry)]


def token_refusal(settings: Settings, authorization: str | None) -> HTTPException | None:
    """Why a request with this ``Authorization`` header may not run the engine, or None.

    Off loopback (or with ``require_token``) the request needs ``Authorization: Bearer
    <token>``: 401 without it or with another token, 403 when the server has no token (it then
    accepts no work at all).
    """
    if not settings.token_required:
        return None
    if settings.token is None:
        return HTTPException(403, "this server accepts no work: no token is configured")
    expected = "Bearer " + settings.token.get_secret_value()
    if not hmac.compare_digest((authorization or "").encode(), expected.encode()):
        return HTTPException(401, "missing or wrong bearer token", {"WWW-Authenticate": "Bearer"})
    return None


def require_token(request: Request, settings: SettingsDep) -> None:
    """Work-starting endpoints and uploads need ``Authorization: Bearer <token>`` off loopback
    (the app checks it for every such route before the route runs; see ``api/app.py``)."""
    refusal = token_refusal(settings, request.headers.get("authorization"))
    if refusal is not None:
        raise refusal


TokenDep = Annotated[None, Depends(require_token)]


def unprocessable(loc: list[Any], msg: str, kind: str = "value_error") -> HTTPException:
    """A 422 shaped like FastAPI's own validation errors, naming the field in ``loc``."""
    return HTTPException(422, [{"loc": loc, "msg": msg, "type": kind}])


def asterism_column(entry: DatabaseEntry, asterism: float, loc: list[Any]) -> int:
    """Index of an asterism in a database's table, or 422 listing the built ones."""
    if not entry.has_errors:
        raise unprocessable(loc, f"database {entry.id!r} has no error table yet: start a job")
    try:
        return asterism_index(entry.db.errors.asterisms_arcmin, asterism)
    except KeyError as exc:
        raise unprocessable(loc, str(exc.args[0])) from None
