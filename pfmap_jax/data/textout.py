"""Numeric columns to text without a Python loop over rows: the writers' fast path. Host-side.

A column becomes an ``[N, W]`` uint8 array of right-aligned characters (0 unused); ``join``
lays columns side by side and drops the zeros. ``fixed(x, d)``: ``d`` decimals, rounded half to
even (``np.rint(x * 10**d)``, ``"%.{d}f"``'s digits but within ~1e-16 of a tie), no ``-0``;
``exact(x)``: the shortest round-trip repr; ``number(x)``: whole values as integers (JSON)."""
from __future__ import annotations

import numpy as np
import pandas as pd

_POW10 = 10 ** np.arange(19, dtype=np.int64)  # 1 .. 1e18
_ZERO, _MINUS, _DOT = ord("0"), ord("-"), ord(".")


def _digits(a: np.ndarray) -> np.ndarray:
    """Digits of non-negative integer values: [N] (1 for 0)."""
    return np.maximum(np.searchsorted(_POW10, a, side="right"), 1)


def _unsigned(a: np.ndarray) -> np.ndarray:
    """Non-negative int64 -> uint32 when they fit (division is several times faster), else uint64."""
    return a.astype(np.uint32) if a.size and a.max() < 2**32 else a.astype(np.uint64)


def _digit_cols(out, q, col: int, n: int) -> int:
    """Write the n lowest decimal digits of q into columns col, col-1, ...; returns the next column."""
    for _ in range(n):
        q, r = np.divmod(q, 10)
        out[:, col] = r
        out[:, col] += _ZERO
        col -= 1
    return col


def integers(v) -> np.ndarray:
    """int64 values [N] -> characters [N, W]."""
    v = np.asarray(v, dtype=np.int64).reshape(-1)
    return _number(v, 0)


def fixed(x, decimals: int) -> np.ndarray:
    """float values [N] -> characters [N, W] with ``decimals`` digits after the point."""
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    if not np.isfinite(x).all():
        raise ValueError("fixed(): values must be finite")
    return _number(np.rint(x * 10.0**decimals).astype(np.int64), decimals)


def _number(q: np.ndarray, d: int) -> np.ndarray:
    """q / 10**d written with d decimals, for int64 q [N] -> [N, W]."""
    n = len(q)
    if n == 0:
        return np.zeros((0, 1), np.uint8)
    neg = q < 0
    a = _unsigned(np.abs(q))
    nw = _digits(a // _POW10[d])  # digits of the whole part
    mw = int(nw.max())
    frac = d + 1 if d else 0
    w = int(neg.any()) + mw + frac
    out = np.empty((n, w), np.uint8)
    col = _digit_cols(out, a, w - 1, d) if d else w - 1
    if d:
        out[:, col] = _DOT
        col -= 1
        a = a // a.dtype.type(_POW10[d])
    _digit_cols(out, a, col, mw)
    first = w - frac - nw  # first column of each row's whole part
    out *= np.arange(w, dtype=np.int32)[None, :] >= first[:, None]  # leading zeros -> unused (0)
    if neg.any():
        r = np.flatnonzero(neg)
        out[r, first[r] - 1] = _MINUS
    return out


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
    return block.tobytes().translate(None, b"\x00")  # the unused cells dropped (a C loop)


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
    return np.ascontiguousarray(block).tobytes().translate(None, b"\x00")
