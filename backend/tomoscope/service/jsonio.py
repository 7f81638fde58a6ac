"""Decoding a request's JSON, the same way for the command line and the web API.

Bytes must be UTF-8 (a latin-1 byte is refused, naming its position). ``NaN``, ``Infinity`` and
numbers beyond the float range (``1e309``) decode to non-finite floats, so that validation can
name the field they were given for instead of a parse error. Nesting deeper than
:data:`MAX_DEPTH` is refused before it is decoded: no recursion limit is ever reached.

Decoding is orjson's (about 4× the standard library's speed on the number arrays of a list of
profiles); a text orjson refuses, or reads otherwise than the standard library (``NaN``,
``1e309``, lone surrogates, integers of 19 digits or more, which orjson turns into floats), is
decoded by the standard library, whose answer and error messages then hold.
"""

from __future__ import annotations

import json
import re
from typing import Any

import orjson

from tomoscope.service.errors import InvalidRequest

MAX_DEPTH = 64
"""Deepest nesting of arrays and objects accepted (a request needs 4)."""

_TOKENS = re.compile(rb'"(?:[^"\\]|\\.)*+"|[\[\]{}]', re.DOTALL)
_NOT_STRUCTURE = b"0123456789.eE+-,: \t\r\n"
# A lone surrogate can only come from a \uD800-\uDFFF escape (the bytes are strict UTF-8): text
# without one has none, and its decoded strings need no walk.
_SURROGATE_ESCAPE = re.compile(rb"\\u[dD][89a-fA-F]")
# orjson reads an integer beyond 64 bits as a float; the standard library keeps it an int. A
# run of 19 digits is found by mapping every digit to 0 and a plain search (a regex backtracks
# through every 17-digit number).
_DIGITS_TO_ZERO = bytes.maketrans(b"123456789", b"000000000")
_LONG_RUN = b"0" * 19


def _depth(data: bytes) -> int:
    """Deepest nesting of ``data``'s arrays and objects (string contents skipped whole)."""
    depth = best = 0
    # Numbers, separators and white space first (in C): they hold no bracket or string delimiter,
    # and in valid JSON no escape sequence loses its backslash or quote by the deletion.
    for m in _TOKENS.finditer(data.translate(None, _NOT_STRUCTURE)):
        c = m.group()
        if c in (b"[", b"{"):
            depth += 1
            if depth > best:
                best = depth
                if best > MAX_DEPTH:
                    break
        elif c in (b"]", b"}"):
            depth -= 1
    return best


def decode_json(data: bytes | str) -> Any:
    """The JSON value of a request body or file; :class:`InvalidRequest` (loc ``()``) if none."""
    if isinstance(data, str):
        try:
            raw = data.encode("utf-8")
        except UnicodeEncodeError:
            raise InvalidRequest.one((), "text is not valid Unicode", "json_invalid") from None
    else:
        raw = data
        try:
            data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise InvalidRequest.one(
                (), f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start})",
                "json_invalid") from None
    if not raw.strip():
        raise InvalidRequest.one((), "empty: a JSON request is expected", "missing")
    if _depth(raw) > MAX_DEPTH:
        raise InvalidRequest.one(
            (), f"JSON nested deeper than {MAX_DEPTH} levels", "json_invalid")
    if _LONG_RUN not in raw.translate(_DIGITS_TO_ZERO):
        try:
            return orjson.loads(raw)
        except orjson.JSONDecodeError:
            pass  # the standard library decides, and words the error
    try:
        value = json.loads(raw.decode("utf-8"))
    except ValueError as exc:
        raise InvalidRequest.one((), f"invalid JSON: {exc}", "json_invalid") from None
    except RecursionError:  # pragma: no cover - the depth check comes first
        raise InvalidRequest.one((), "JSON nested too deeply", "json_invalid") from None
    if _SURROGATE_ESCAPE.search(raw):
        _check_strings(value, ())
    return value


def _bad_text(s: str) -> bool:
    try:
        s.encode("utf-8")
    except UnicodeEncodeError:
        return True
    return False


def _check_strings(value: Any, loc: tuple[str | int, ...]) -> None:
    """Refuse a lone surrogate (``"\\ud800"``, valid JSON, not Unicode) where it occurs."""
    if isinstance(value, str):
        if _bad_text(value):
            raise InvalidRequest.one(loc, "contains a lone surrogate: not valid Unicode text",
                                     "string_unicode")
    elif isinstance(value, dict):
        for key, item in value.items():
            if _bad_text(key):
                raise InvalidRequest.one((*loc, key), (
                    "this key contains a lone surrogate: not valid Unicode text"),
                    "string_unicode")
            _check_strings(item, (*loc, key))
    elif isinstance(value, list):
        for i, item in enumerate(value):
            if isinstance(item, (str, dict, list)):
                _check_strings(item, (*loc, i))
