"""One in-memory cache for everything tomoscope keeps for the next call: thread-safe, bounded
by the estimated bytes of what it holds, least recently used out first.

:class:`MemoryCache` wraps :class:`cachetools.LRUCache` (which is not thread-safe) with a lock,
sizes each value once with :func:`nbytes` when it is stored, and computes a missing value once
per key (:meth:`MemoryCache.get_or_compute`: concurrent callers of the same key wait for the
first one's result instead of repeating the work). A value larger than the whole bound is
returned but not kept. :meth:`MemoryCache.view` gives a part of one cache under a key prefix,
so that many owners (one per served database) share one bound.
"""

from __future__ import annotations

import dataclasses
import sys
import threading
from collections.abc import Callable, Hashable, Iterator
from typing import Any, TypeVar

import numpy as np
from cachetools import LRUCache

T = TypeVar("T")

_SAMPLE = 32
"""Elements of a long list, tuple or set actually sized; the rest are estimated from them."""
_MAX_DEPTH = 16


def nbytes(obj: Any) -> int:
    """Estimated memory held by ``obj`` in bytes, following what it contains.

    numpy arrays count their ``nbytes`` (a view counts its own extent too: what it keeps alive
    is at least that), bytes and str their length, containers, dataclasses, pydantic models and
    objects with a ``__dict__`` or ``__slots__`` the sum of their parts (an object reached twice
    counts once); a list, tuple or set of more than a few dozen elements is estimated from an
    evenly spaced sample of them. pandas objects count their columns' ``memory_usage``.
    """
    return _size(obj, set(), 0)


def _size(obj: Any, seen: set[int], depth: int) -> int:
    if id(obj) in seen:
        return 0
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        return int(obj.nbytes) + 112
    if isinstance(obj, (bytes, bytearray, str, int, float, complex, bool)) or obj is None:
        return sys.getsizeof(obj)
    if isinstance(obj, memoryview):
        return int(obj.nbytes) + sys.getsizeof(obj)
    if isinstance(obj, np.generic):
        return int(obj.nbytes) + 32
    if depth >= _MAX_DEPTH:
        return sys.getsizeof(obj)
    d = depth + 1
    if isinstance(obj, dict):
        return sys.getsizeof(obj) + sum(_size(k, seen, d) + _size(v, seen, d)
                                        for k, v in obj.items())
    if isinstance(obj, (list, tuple, set, frozenset)):
        base = sys.getsizeof(obj)
        n = len(obj)
        if n <= 2 * _SAMPLE:
            return base + sum(_size(x, seen, d) for x in obj)
        items = obj if isinstance(obj, (list, tuple)) else list(obj)
        step = n / _SAMPLE
        sample = [items[int(k * step)] for k in range(_SAMPLE)]
        return base + int(sum(_size(x, seen, d) for x in sample) * n / _SAMPLE)
    memory_usage = getattr(obj, "memory_usage", None)
    if callable(memory_usage) and type(obj).__module__.startswith("pandas"):
        try:
            usage = memory_usage(index=True, deep=False)
        except TypeError:
            usage = 0
        return int(np.sum(usage)) + sys.getsizeof(object())
    total = sys.getsizeof(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        for f in dataclasses.fields(obj):
            total += _size(getattr(obj, f.name, None), seen, d)
        return total
    attrs = getattr(obj, "__dict__", None)
    if isinstance(attrs, dict):
        total += _size(attrs, seen, d)
    for cls in type(obj).__mro__:
        for name in getattr(cls, "__slots__", ()):
            if name not in ("__dict__", "__weakref__") and hasattr(obj, name):
                total += _size(getattr(obj, name), seen, d)
    extra = getattr(obj, "__pydantic_extra__", None)
    if isinstance(extra, dict):
        total += _size(extra, seen, d)
    return total


_MISSING = object()


class MemoryCache:
    """A thread-safe LRU map whose values' estimated sizes (:func:`nbytes`) sum to at most
    ``max_bytes``."""

    def __init__(self, max_bytes: int, sizeof: Callable[[Any], int] = nbytes) -> None:
        if max_bytes <= 0:
            raise ValueError(f"max_bytes must be > 0, not {max_bytes}")
        self.max_bytes = int(max_bytes)
        self._sizeof = sizeof
        # values are stored as (value, size): the size is estimated once, outside the lock
        self._data: LRUCache[Hashable, tuple[Any, int]] = LRUCache(
            maxsize=self.max_bytes, getsizeof=lambda item: item[1])
        self._lock = threading.Lock()
        self._computing: dict[Hashable, threading.Lock] = {}
        self.hits = 0
        self.misses = 0

    def __len__(self) -> int:
        with self._lock:
            return len(self._data)

    def __contains__(self, key: Hashable) -> bool:
        with self._lock:
            return key in self._data

    @property
    def current_bytes(self) -> int:
        """The estimated bytes held now (never more than ``max_bytes``)."""
        with self._lock:
            return int(self._data.currsize)

    def keys(self) -> list[Hashable]:
        with self._lock:
            return list(self._data.keys())

    def get(self, key: Hashable, default: Any = None) -> Any:
        """The value under ``key`` (now the most recently used), or ``default``."""
        with self._lock:
            item: Any = self._data.get(key, _MISSING)
            if item is _MISSING:
                self.misses += 1
                return default
            self.hits += 1
            return item[0]

    def put(self, key: Hashable, value: T) -> T:
        """Keep ``value`` under ``key``, evicting the least recently used values as needed; a
        value larger than ``max_bytes`` is not kept. Returns ``value``."""
        size = max(1, int(self._sizeof(value)))
        with self._lock:
            if size > self.max_bytes:
                self._data.pop(key, None)
            else:
                self._data[key] = (value, size)
        return value

    def pop(self, key: Hashable) -> Any:
        with self._lock:
            item = self._data.pop(key, None)
        return None if item is None else item[0]

    def get_or_compute(self, key: Hashable, make: Callable[[], T]) -> T:
        """The value under ``key``, made by ``make()`` if missing; ``make`` runs once per key at
        a time (the others asking for the same key wait for it). Its exceptions propagate and
        nothing is kept."""
        with self._lock:
            item: Any = self._data.get(key, _MISSING)
            if item is not _MISSING:
                self.hits += 1
                return item[0]  # type: ignore[no-any-return]
            self.misses += 1
            lock = self._computing.setdefault(key, threading.Lock())
        try:
            with lock:
                with self._lock:
                    item = self._data.get(key, _MISSING)
                if item is not _MISSING:
                    return item[0]  # type: ignore[no-any-return]
                return self.put(key, make())
        finally:
            with self._lock:
                if self._computing.get(key) is lock:
                    del self._computing[key]

    def discard(self, match: Callable[[Hashable], bool]) -> int:
        """Remove every key for which ``match(key)`` is true; returns how many."""
        with self._lock:
            gone = [k for k in self._data.keys() if match(k)]
            for k in gone:
                self._data.pop(k, None)
        return len(gone)

    def clear(self) -> None:
        with self._lock:
            self._data.clear()

    def view(self, prefix: Hashable) -> CacheView:
        """The part of this cache whose keys are ``(prefix, key)``."""
        return CacheView(self, prefix)


class CacheView:
    """The keys ``(prefix, key)`` of a :class:`MemoryCache`, used as a cache of their own: the
    owners of many views share one memory bound."""

    def __init__(self, cache: MemoryCache, prefix: Hashable) -> None:
        self.cache = cache
        self.prefix = prefix

    def get(self, key: Hashable, default: Any = None) -> Any:
        return self.cache.get((self.prefix, key), default)

    def put(self, key: Hashable, value: T) -> T:
        return self.cache.put((self.prefix, key), value)

    def get_or_compute(self, key: Hashable, make: Callable[[], T]) -> T:
        return self.cache.get_or_compute((self.prefix, key), make)

    def __contains__(self, key: Hashable) -> bool:
        return (self.prefix, key) in self.cache

    def keys(self) -> Iterator[Hashable]:
        for k in self.cache.keys():
            if isinstance(k, tuple) and len(k) == 2 and k[0] == self.prefix:
                yield k[1]

    def clear(self) -> None:
        """Forget every value of this view (the other views keep theirs)."""
        prefix = self.prefix
        self.cache.discard(lambda k: isinstance(k, tuple) and len(k) == 2 and k[0] == prefix)
