"""``POST /uploads``: a profile file of any format the readers take becomes a new served
database."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, File, HTTPException, Query, Request, UploadFile

from tomoscope.api import contract
from tomoscope.api.deps import LARGE_ENGINE_WORK, EnginePoolDep, RegistryDep, SettingsDep, StateDep
from tomoscope.api.models import UploadOut
from tomoscope.api.registry import DEFAULT_ID
from tomoscope.api.uploads import UploadRejected, UploadStore, sniff_format
from tomoscope.fourier.system import SystemConfig
from tomoscope.service.admission import Overloaded

router = APIRouter(prefix="/uploads", tags=["uploads"])
CHUNK = 1 << 16

UploadFormat = Literal["auto", "csv", "fits", "ini", "scidar", "csv-wide", "csv-long",
                       "fits-table", "fits-image", "tomoscope", "tiptop-ini", "json"]
"""``auto`` (from the first bytes), every format name of the readers (``READ_FORMATS``), and
their short names ``csv``, ``fits``, ``ini`` (the kind resolved from the content)."""


@router.post("", operation_id="upload_profiles", status_code=201,
             dependencies=[LARGE_ENGINE_WORK])
async def upload_profiles(
    request: Request,
    settings: SettingsDep,
    registry: RegistryDep,
    pool: EnginePoolDep,
    state: StateDep,
    file: Annotated[UploadFile, File(description="profile file: CSV (wide or long), FITS "
                                     "(table, ESO image, tomoscope's own), TipTop ini, JSON, "
                                     "Stereo-SCIDAR text")],
    format: Annotated[UploadFormat, Query(
        description="the file's format; auto: from its first bytes")] = "auto",
) -> UploadOut:
    """Read a profile file into a new database (its id is answered).

    Uploads of a few hundred profiles get their errors at once for the default database's system
    and asterisms; larger ones hold profiles only until a job computes their errors. 413 over the
    size limit; 422 naming row and column for a malformed file, or one over the limits of
    profiles, altitude bins or (for the errors computed at once) work; 507 when the server's
    storage is full (nothing is stored then).
    """
    store: UploadStore = state.uploads
    head = await file.read(CHUNK)
    fmt = sniff_format(head, format)
    path = store.incoming_path(fmt)
    size = 0
    try:
        with open(path, "wb") as fh:
            chunk = head
            while chunk:
                size += len(chunk)
                if size > settings.max_body_bytes:
                    raise HTTPException(413, f"upload larger than {settings.max_body_bytes} bytes")
                fh.write(chunk)
                chunk = await file.read(CHUNK)
    except BaseException:
        path.unlink(missing_ok=True)
        raise
    default = registry.get(DEFAULT_ID)
    if default is not None and default.has_errors:
        system, asterisms = default.db.system, default.db.errors.asterisms_arcmin.tolist()
    else:
        system, asterisms = SystemConfig(), [1.0, 2.0, 4.0]
    try:
        entry, report = await pool.run(
            lambda: store.ingest(
                path, fmt,
                max_profiles=settings.max_profiles_per_upload,
                max_layers=settings.max_layers,
                compute_up_to=settings.small_upload_profiles,
                system=system,
                asterisms_arcmin=asterisms,
                max_bytes=settings.max_body_bytes,
                limits=contract.limits(request),
                gate=contract.memory_gate(request),
            )
        )
    except Overloaded as exc:
        raise contract.busy(exc) from None
    except UploadRejected as exc:
        raise HTTPException(422, [{
            "loc": ["body", "file"], "msg": str(exc), "type": exc.kind,
            "row": exc.row, "column": exc.column,
        }]) from None
    finally:
        path.unlink(missing_ok=True)
    s = entry.summary()
    return UploadOut(
        id=entry.id,
        n_profiles=s["n_profiles"],
        n_layers=s["n_layers"],
        has_errors=s["has_errors"],
        asterisms_arcmin=s["asterisms_arcmin"],
        report=report,
    )
