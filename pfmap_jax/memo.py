"""A few-entry cache keyed by the identity of objects (host-side, no JAX): batches and databases
are never changed in place, and an entry holds its objects, so an ``id`` is never reused while
it lives."""
from __future__ import annotations

import weakref

_ALL: "weakref.WeakSet[IdentityCache]" = weakref.WeakSet()


class IdentityCache:
    """``get(objs, make, extra)``: ``make()``'s value for the objects ``objs`` (by identity) and
    the hashable ``extra``, kept for the last ``size`` keys (the oldest entry goes first)."""

    def __init__(self, size: int):
        if size < 1:
            raise ValueError(f"size must be >= 1, got {size}")
        self.size = int(size)
        self._entries: dict = {}
        _ALL.add(self)

    def get(self, objs: tuple, make, extra=()):
        key = (tuple(map(id, objs)), extra)
        hit = self._entries.get(key)
        if hit is not None and all(a is b for a, b in zip(hit[0], objs)):
            return hit[1]
        if key not in self._entries and len(self._entries) >= self.size:
            self._entries.pop(next(iter(self._entries)))
        self._entries[key] = (tuple(objs), make())
        return self._entries[key][1]

    def clear(self) -> None:
        self._entries.clear()

    def __len__(self) -> int:
        return len(self._entries)


def clear_all() -> None:
    """Empty every ``IdentityCache`` of the process (a benchmark's second run then computes every
    per-batch value again instead of reading the first run's)."""
    for cache in list(_ALL):
        cache.clear()
