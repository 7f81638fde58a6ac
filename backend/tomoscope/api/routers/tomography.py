"""``POST /tomography``: the tomographic error of profiles sent in the request.

Same body and answer as ``tomoscope tomo``: the request is handed to the function the command
uses (``tomoscope.fourier.request.evaluate_request``), so the two cannot drift; this layer
adds the limits and the HTTP errors.
"""

from __future__ import annotations

import re
from typing import Any

from fastapi import APIRouter
from pydantic import BaseModel, ConfigDict, Field

from tomoscope.api.deps import EnginePoolDep, SettingsDep, unprocessable
from tomoscope.api.models import SystemOverrides, TomographyResult
from tomoscope.fourier.system import SystemConfigError

router = APIRouter(tags=["tomography"])


class ProfileIn(BaseModel):
    """Layers: ``heights_m`` + ``cn2dh`` (J in m^(1/3)), or ``heights_m`` + ``fractions`` + r0."""

    model_config = ConfigDict(extra="forbid")

    heights_m: list[float] = Field(min_length=1)
    cn2dh: list[float] | None = None
    fractions: list[float] | None = None
    r0_m: float | None = Field(default=None, gt=0)


class TomographyRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    profile: ProfileIn
    system: SystemOverrides | None = None


_FIELD = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)\s*:")


def _error_loc(exc: Exception, base: list[Any]) -> list[Any]:
    """Where a rejected request went wrong, from the field the lower layers name."""
    if isinstance(exc, SystemConfigError):
        return [*base, "system", exc.field]
    field = getattr(exc, "field", None)
    if isinstance(field, str):
        return [*base, *field.split(".")]
    m = _FIELD.match(str(exc))
    if m:
        name = m.group(1)
        return [*base, "profile", name] if name in ProfileIn.model_fields else [*base, name]
    return base


def _check_limits(req: TomographyRequest, max_layers: int, loc: list[Any]) -> None:
    p = req.profile
    for name in ("heights_m", "cn2dh", "fractions"):
        values = getattr(p, name)
        if values is not None and len(values) > max_layers:
            raise unprocessable([*loc, "profile", name], f"more than {max_layers} layers")


def _evaluate(body: list[dict[str, Any]]) -> list[dict[str, Any]]:
    from tomoscope.fourier.request import evaluate_request

    return [evaluate_request(obj) for obj in body]


@router.post("/tomography", operation_id="tomography")
async def tomography(
    body: TomographyRequest | list[TomographyRequest],
    settings: SettingsDep,
    pool: EnginePoolDep,
) -> TomographyResult | list[TomographyResult]:
    """Tomographic error (total, tomography, noise in nm) of one profile or a list of them.

    The body is the JSON request of ``tomoscope tomo``; a list is answered by a list. A
    malformed request gets 422 naming the field (``loc``), as the command's exit status 2 does.
    """
    many = isinstance(body, list)
    reqs = body if isinstance(body, list) else [body]
    if many and len(reqs) > settings.max_profiles_per_request:
        raise unprocessable(["body"], f"more than {settings.max_profiles_per_request} requests")
    if many and not reqs:
        raise unprocessable(["body"], "empty list")
    objs = []
    for k, r in enumerate(reqs):
        _check_limits(r, settings.max_layers, ["body", k] if many else ["body"])
        objs.append(r.model_dump(exclude_unset=True))
    try:
        answers = await pool.run(_evaluate, objs)
    except (SystemConfigError, ValueError, KeyError, TypeError) as exc:
        raise unprocessable(_error_loc(exc, ["body"]), _message(exc)) from None
    except Exception as exc:
        # The command's own bad-input error (tomoscope.cli.main.CLIError) is a 422 too.
        if type(exc).__name__ == "CLIError":
            raise unprocessable(_error_loc(exc, ["body"]), _message(exc)) from None
        raise
    out = [TomographyResult.model_validate(a) for a in answers]
    return out if many else out[0]


def _message(exc: Exception) -> str:
    return str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
