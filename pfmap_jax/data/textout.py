"""Numeric columns to text without a Python loop over rows: the fast path of the writers.

Host-side NumPy. A column becomes a ``[N, W]`` uint8 array of characters, right-aligned, the
unused cells 0; ``join`` lays columns and separators side by side and drops the zeros, giving
the bytes of N lines. Millions of rows a second on one core, where ``DataFrame.to_csv`` with a
float format manages a few hundred thousand.

Integers are written in full; ``fixed(x, d)`` writes ``d`` decimals, the value rounded half to
even after scaling (``np.rint(x * 10**d)``: the same digits as ``"%.{d}f"`` except where x
lies within about 1e-16 relative of a rounding tie), and a value that rounds to zero is written
without a minus sign. ``exact(x)`` is Python's shortest round-trip ``repr`` of each float (slow
path, pandas' ``astype(str)``); ``number(x)`` writes whole values as integers and others
exactly, as JSON wants them.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

_POW10 = 10 ** np.arange(19, dtype=np.int64)  # 1 .. 1e18
_ZERO, _MINUS, _DOT = ord("0"), ord("-"), ord(".")


def _digits(a: np.ndarray) -> np.ndarray:
    """Digits of non-negative int64 values: [N] (1 for 0)."""
    return np.maximum(np.searchsorted(_POW10, a, side="right"), 1)


def integers(v) -> np.ndarray:
    """int64 values [N] -> characters [N, W]."""
    v = np.asarray(v, dtype=np.int64).reshape(-1)
    if v.size == 0:
        return np.zeros((0, 1), np.uint8)
    neg = v < 0
    a = np.abs(v)
    nd = _digits(a)
    w = int(nd.max()) + int(neg.any())
    out = np.zeros((len(v), w), np.uint8)
    for i in range(int(nd.max())):
        d = (a // _POW10[i]) % 10
        out[:, w - 1 - i] = np.where(i < nd, _ZERO + d, 0)
    if neg.any():
        r = np.flatnonzero(neg)
        out[r, w - 1 - nd[r]] = _MINUS
    return out


def fixed(x, decimals: int) -> np.ndarray:
    """float values [N] -> characters [N, W] with ``decimals`` digits after the point."""
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    if not np.isfinite(x).all():
        raise ValueError("fixed(): values must be finite")
    q = np.rint(x * 10.0**decimals).astype(np.int64)
    scale = _POW10[decimals]
    a = np.abs(q)
    whole = integers(np.where(q < 0, -(a // scale), a // scale))  # sign on the whole part ...
    neg0 = (q < 0) & (a // scale == 0)  # ... and where that is 0 (-0.25), a "-" before its "0"
    if neg0.any():
        whole = np.concatenate([np.zeros((len(q), 1), np.uint8), whole], axis=1)
        r = np.flatnonzero(neg0)
        whole[r, -2] = _MINUS
    if decimals == 0:
        return whole
    frac = np.empty((len(q), decimals + 1), np.uint8)
    frac[:, 0] = _DOT
    f = a % scale
    for i in range(decimals):
        frac[:, decimals - i] = _ZERO + (f // _POW10[i]) % 10
    return np.concatenate([whole, frac], axis=1)


def strings(values) -> np.ndarray:
    """A sequence of ASCII strings [N] -> characters [N, W]."""
    b = np.asarray(list(values), dtype=bytes)
    if b.size == 0:
        return np.zeros((0, 1), np.uint8)
    w = b.dtype.itemsize
    return np.frombuffer(b.tobytes(), np.uint8).reshape(len(b), w)


def exact(x) -> np.ndarray:
    """float values [N] -> their shortest round-trip repr, as characters [N, W]."""
    return strings(pd.Series(np.asarray(x, np.float64).reshape(-1)).astype(str))


def number(x) -> np.ndarray:
    """Values [N] -> integers where every value is whole (and < 2**53), else exact reprs."""
    v = np.asarray(x).reshape(-1)
    if v.dtype.kind in "iu":
        return integers(v)
    v = v.astype(np.float64)
    if np.all(v % 1 == 0) and np.all(np.abs(v) < 2**53):
        return integers(v.astype(np.int64))
    return exact(v)


def literal(text: str, n: int) -> np.ndarray:
    """The same text on each of n rows: [n, len(text)]."""
    row = np.frombuffer(text.encode(), np.uint8)
    return np.broadcast_to(row, (n, len(row)))


def join(columns) -> bytes:
    """Character arrays [N, W_i] (columns and separators, in order) -> the bytes of N lines
    (each gets a newline)."""
    columns = list(columns)
    n = columns[0].shape[0]
    block = np.concatenate(columns + [literal("\n", n)], axis=1)
    flat = block.reshape(-1)
    return flat[flat != 0].tobytes()


def rows(columns, n_rows: int | None = None) -> np.ndarray:
    """Like ``join`` but kept as one padded [N, W] array per line (for interleaving lines)."""
    columns = list(columns)
    n = columns[0].shape[0] if n_rows is None else n_rows
    return np.concatenate(columns + [literal("\n", n)], axis=1)


def pad_to(a: np.ndarray, w: int) -> np.ndarray:
    """[N, W0] -> [N, w] with zeros on the right (w >= W0)."""
    return np.pad(a, ((0, 0), (0, w - a.shape[1])))


def squeeze(block: np.ndarray) -> bytes:
    """Any array of characters with 0 for unused cells -> its bytes in order, zeros dropped."""
    flat = np.ascontiguousarray(block).reshape(-1)
    return flat[flat != 0].tobytes()
