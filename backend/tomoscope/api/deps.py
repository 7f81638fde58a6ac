"""Dependency aliases shared by the routers (FastAPI full-stack template style): the parts of
the application's state (:class:`tomoscope.api.state.AppState`) a route takes, typed."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import Depends, HTTPException, Path, Request

from tomoscope.api.engine_pool import EnginePool
from tomoscope.api.jobs import JobManager
from tomoscope.api.registry import DatabaseEntry, DatabaseRegistry
from tomoscope.api.security import ENGINE_WORK as ENGINE_WORK  # the route markers, with the deps
from tomoscope.api.security import LARGE_ENGINE_WORK as LARGE_ENGINE_WORK
from tomoscope.api.settings import Settings
from tomoscope.api.state import AppState, state_of
from tomoscope.database.model import asterism_index

DB_ID_PATTERN = r"^[A-Za-z0-9_-]{1,64}$"


def get_state(request: Request) -> AppState:
    return state_of(request.app)


StateDep = Annotated[AppState, Depends(get_state)]


def get_settings(state: StateDep) -> Settings:
    return state.settings


def get_registry(state: StateDep) -> DatabaseRegistry:
    return state.registry


def get_jobs(state: StateDep) -> JobManager:
    return state.jobs


def get_engine_pool(state: StateDep) -> EnginePool:
    return state.engine_pool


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
