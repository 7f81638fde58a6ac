"""The request decoder's structural checks against the decoded value itself."""

from __future__ import annotations

import json
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tomoscope.service.errors import InvalidRequest
from tomoscope.service.jsonio import MAX_DEPTH, _depth, decode_json

tricky_text = st.text(alphabet=st.sampled_from(list('[]{}"\\:,. 0123456789eEu+-abc\n\té')),
                      max_size=12)
values = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=False) | st.integers() | tricky_text,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(tricky_text, inner, max_size=4),
    max_leaves=30,
)


def nesting(v: Any) -> int:
    if isinstance(v, list):
        return 1 + max((nesting(x) for x in v), default=0)
    if isinstance(v, dict):
        return 1 + max((nesting(x) for x in v.values()), default=0)
    return 0


@settings(max_examples=300, deadline=None)
@given(values, st.booleans())
def test_depth_is_the_nesting_of_the_decoded_value(v: Any, ascii_only: bool) -> None:
    text = json.dumps(v, ensure_ascii=ascii_only).encode("utf-8")
    assert _depth(text) == nesting(v)


def test_too_deep_is_refused_and_brackets_in_strings_do_not_count() -> None:
    deep = b"[" * (MAX_DEPTH + 1) + b"]" * (MAX_DEPTH + 1)
    with pytest.raises(InvalidRequest, match="nested deeper"):
        decode_json(deep)
    assert decode_json(json.dumps({"a": "[" * 500}).encode()) == {"a": "[" * 500}


@pytest.mark.parametrize("text", [b'{"a": "\\ud800"}', b'{"\\udfff": 1}', b'["x\\uDbFf"]'])
def test_lone_surrogates_are_refused(text: bytes) -> None:
    with pytest.raises(InvalidRequest, match="lone surrogate"):
        decode_json(text)


def test_surrogate_pairs_and_escaped_backslashes_pass() -> None:
    assert decode_json(b'{"a": "\\ud83d\\ude00"}') == {"a": "\U0001F600"}
    assert decode_json(b'{"a": "\\\\ud800"}') == {"a": "\\ud800"}


def _same(a: Any, b: Any) -> bool:
    """Equal values of equal types all the way down (1 and 1.0 differ; -0.0 and 0.0 differ)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, dict):
        return list(a) == list(b) and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, float):
        return a == b and str(a) == str(b)
    return bool(a == b)


@settings(max_examples=400, deadline=None)
@given(values, st.booleans())
def test_decoder_reads_what_the_standard_library_reads(v: Any, ascii_only: bool) -> None:
    """The fast decoder (orjson) and the standard library's agree on every value, number types
    included (integers of any size stay integers)."""
    text = json.dumps(v, ensure_ascii=ascii_only)
    assert _same(decode_json(text.encode("utf-8")), json.loads(text))


@pytest.mark.parametrize("text, expected", [
    (b'{"x": NaN}', "nan"), (b'{"x": Infinity}', "inf"), (b'{"x": 1e309}', "inf"),
    (b'{"x": 123456789012345678901234567890}', "123456789012345678901234567890"),
])
def test_what_orjson_refuses_or_reads_otherwise_is_decoded_as_the_standard_library_does(
        text: bytes, expected: str) -> None:
    assert str(decode_json(text)["x"]) == expected
