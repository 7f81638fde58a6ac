"""Errors of a request: where (``loc``, a path into the request) and what, for every adapter.

The web API answers them as a 422 ``{"detail": [{"loc": ["body", ...], "msg", "type"}]}``; the
command line prints the first as one line ``FIELD: message`` (``FIELD`` the dotted path,
``[1].profile.cn2dh[0]``) and exits with status 2.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

Loc = tuple[str | int, ...]
MAX_PROBLEMS = 20
"""Problems reported for one request at most (a list of 1000 bad values names the first 20)."""


def clean_text(s: str) -> str:
    """``s`` with what UTF-8 cannot carry (lone surrogates, ``"\\ud800"``) escaped."""
    try:
        s.encode("utf-8")
    except UnicodeEncodeError:
        return s.encode("utf-8", "backslashreplace").decode("utf-8")
    return s


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a request: ``loc`` relative to the request's root."""

    loc: Loc
    msg: str
    type: str = "value_error"

    def dotted(self) -> str:
        return dotted(self.loc)

    def to_dict(self, prefix: Sequence[str | int] = ()) -> dict[str, Any]:
        return {"loc": [*prefix, *self.loc], "msg": self.msg, "type": self.type}


def dotted(loc: Sequence[str | int]) -> str:
    """``("profile", "cn2dh", 1)`` → ``profile.cn2dh[1]``; ``(2, "system")`` → ``[2].system``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + part
    return out or "request"


class InvalidRequest(ValueError):
    """A request refused before any work: malformed, outside the model, or over a limit."""

    def __init__(self, problems: Iterable[Problem]) -> None:
        self.problems = _unique(problems)
        if not self.problems:
            self.problems = [Problem((), "invalid request")]
        first = self.problems[0]
        super().__init__(f"{first.dotted()}: {first.msg}")

    @classmethod
    def one(cls, loc: Loc, msg: str, kind: str = "value_error") -> InvalidRequest:
        return cls([Problem(loc, msg, kind)])

    def at(self, prefix: Loc) -> InvalidRequest:
        """The same problems under ``prefix`` (a list item's index)."""
        return InvalidRequest(Problem((*prefix, *p.loc), p.msg, p.type) for p in self.problems)

    def detail(self, prefix: Sequence[str | int] = ("body",)) -> list[dict[str, Any]]:
        return [p.to_dict(prefix) for p in self.problems]


def _unique(problems: Iterable[Problem]) -> list[Problem]:
    seen: set[tuple[Loc, str]] = set()
    out = []
    for p in problems:
        p = Problem(tuple(clean_text(x) if isinstance(x, str) else x for x in p.loc),
                    clean_text(p.msg), p.type)
        if (p.loc, p.msg) not in seen:
            seen.add((p.loc, p.msg))
            out.append(p)
            if len(out) >= MAX_PROBLEMS:
                break
    return out


def _message(e: dict[str, Any], loc: Loc) -> str:
    """A pydantic error in the words of the contract (the bound, not the input)."""
    kind = e["type"]
    ctx = e.get("ctx") or {}
    bounds = {"greater_than_equal": (">=", "ge"), "less_than_equal": ("<=", "le"),
              "greater_than": (">", "gt"), "less_than": ("<", "lt")}
    if kind in bounds:
        op, key = bounds[kind]
        value = ctx.get(key)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return f"must be {op} {value:g}"
    if kind == "finite_number":
        return "must be finite (NaN, infinity or a number beyond the float range given)"
    if kind in ("float_type", "float_parsing"):
        return "must be a number (not a string or a boolean)"
    if kind in ("int_type", "int_parsing", "int_from_float"):
        return "must be an integer (not a string, a boolean or a fraction)"
    if kind == "bool_type":
        return "must be true or false"
    if kind == "extra_forbidden":
        if len(loc) >= 2 and loc[-2] == "system":
            from tomoscope.service.models import SystemIn

            return ("unknown system parameter; known: "
                    + ", ".join(sorted(SystemIn.model_fields)))
        return "unknown field"
    if kind == "missing":
        return "missing"
    return str(e["msg"])


def from_validation_error(exc: Any, prefix: Loc = (), root: Loc = ()) -> InvalidRequest:
    """A pydantic ``ValidationError`` as problems: its locations and messages, never its input
    (which may be NaN or a lone surrogate: neither can be written as JSON). ``root`` is where
    the validated object sits in the request (for messages only)."""
    problems = []
    for e in exc.errors(include_url=False, include_input=False, include_context=True):
        loc = tuple(x for x in e["loc"] if not (isinstance(x, str) and x.startswith("function-")))
        problems.append(Problem((*prefix, *loc), _message(e, (*root, *loc)), str(e["type"])))
    return InvalidRequest(problems)
