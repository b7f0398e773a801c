"""The batch layout of the path stage (``path.walk``, ``path.shortcut``): the short layout
(``T_CELLS`` cells per path) against the same descent at full length (``H*W`` cells), bit for
bit (``np.array_equal``), on walled grids with paths over ``T_CELLS`` cells (which send the
batch to the full length), unreachable targets and blocked starts; and the walk's helpers
against ``jnp.searchsorted``.
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pfmap_jax.grid import GridConfig
from pfmap_jax.path.relax import distance_to_target
from pfmap_jax.path.shortcut import batch_shortcut_paths
from pfmap_jax.path.walk import T_CELLS, batch_paths, descend, lower_bound, resample

G = GridConfig()


def _assert_rows_equal(a, b, what):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape and a.dtype == b.dtype, what
    if not np.array_equal(a, b, equal_nan=True):
        rows = int((a != b).reshape(a.shape[0], -1).any(axis=1).sum())
        raise AssertionError(f"{what}: {rows} of {a.shape[0]} rows differ")


# ----------------------------------------------------------------------------- edge cases


def _walled(n=24, seed=0, long=True):
    """Cost maps with walls (paths longer than T_CELLS unless ``long`` is False, unreachable
    targets, blocked starts, open fields) and their converged distances; the start is the
    agent (cell (0, 9))."""
    rng = np.random.default_rng(seed)
    h, w = G.shape
    cost = rng.uniform(0.05, 2.0, (n, h, w)).astype(np.float32)
    for b in range(n):
        kind = b % 4 if long else 1 + b % 3
        if kind == 0:  # serpentine: walls across the grid with alternating gaps (> 64 cells)
            for r in range(3, h - 1, 4):
                cost[b, r, :] = np.inf
                cost[b, r, (w - 1) if (r // 4) % 2 == 0 else 0] = 1.0
        elif kind == 1:  # target walled off
            cost[b, 20, :] = np.inf
        elif kind == 2:  # start cell blocked
            cost[b, 0, 9] = np.inf
    target = np.stack([np.full(n, h - 1), rng.integers(0, w, n)], 1).astype(np.int32)
    target[slice(1, None, 4) if long else slice(0, None, 3), 0] = h - 2
    cj = jnp.asarray(cost)
    dist, _ = jax.jit(jax.vmap(lambda c, t: distance_to_target(c, t, cell=G.cell)))(cj, jnp.asarray(target))
    start = np.zeros((n, 2), np.float32)
    dest = np.stack([G.x_min + (target[:, 0] + 0.5) * G.cell, G.y_min + (target[:, 1] + 0.5) * G.cell], 1)
    return dist, cj, jnp.asarray(start), jnp.asarray(dest.astype(np.float32))


@functools.partial(jax.jit, static_argnames=("shortcut", "t_cells"))
def _paths(dist, cost, start, dest, shortcut, t_cells=T_CELLS):
    return (batch_shortcut_paths if shortcut else batch_paths)(dist, cost, start, dest, G, 12, t_cells)


def _full(*a, shortcut):
    """The full-length layout for every batch (``t_cells = H*W``: no path is longer)."""
    return _paths(*a, shortcut, G.rows * G.cols)


@pytest.mark.parametrize("shortcut", [False, True])
def test_fallback_long_unreachable_blocked(shortcut):
    """Paths longer than T_CELLS send the batch to the full length; unreachable targets and
    blocked starts give the straight-line fallback; the short layout is the full length's bits."""
    dist, cost, start, dest = _walled()
    long = jax.jit(lambda *a: descend(*a, G)[3])
    assert bool(long(dist, cost, start, dest))  # the serpentine rows are longer than 64 cells
    full = _full(dist, cost, start, dest, shortcut=shortcut)
    for got, want in zip(_paths(dist, cost, start, dest, shortcut), full):
        _assert_rows_equal(want, got, "long batch")
    assert np.isfinite(np.asarray(full[0])).all()
    sub = _walled(long=False)  # without the long rows the short layout runs (same shapes: no compile)
    assert not bool(long(*sub))
    new = _paths(*sub, shortcut)
    for got, want in zip(new, _full(*sub, shortcut=shortcut)):
        _assert_rows_equal(want, got, "short layout")
    assert not np.all(np.asarray(new[1])) and np.any(np.asarray(new[1]))  # reached and unreached rows
    # a non-finite start anywhere takes the full length too (NaN where the start is)
    bad = sub[2].at[0, 0].set(jnp.nan)
    assert bool(long(sub[0], sub[1], bad, sub[3]))
    got = _paths(sub[0], sub[1], bad, sub[3], shortcut)[0]
    assert np.isnan(np.asarray(got[0])).any() and np.isfinite(np.asarray(got[1:])).all()


def test_lower_bound_is_searchsorted():
    rng = np.random.default_rng(4)
    for m in (3, 65):
        s = np.sort(rng.integers(0, 6, (200, m)).astype(np.float32), axis=1)  # ties
        t = rng.uniform(-1, 7, (200, 12)).astype(np.float32)
        t[:, :min(3, m)] = s[:, :3]  # exactly on entries
        got = jax.jit(jax.vmap(lower_bound))(s, t)
        ref = jax.vmap(lambda a, b: jnp.searchsorted(a, b, side="left"))(s, t)
        assert np.array_equal(np.asarray(got), np.asarray(ref)), m
        # NaN sorts last, as in searchsorted: NaN queries, and NaN tails of s
        s[:50, m // 2:] = np.nan
        t[::3, 1] = np.nan
        got = jax.jit(jax.vmap(lower_bound))(s, t)
        ref = jax.vmap(lambda a, b: jnp.searchsorted(a, b, side="left"))(s, t)
        assert np.array_equal(np.asarray(got), np.asarray(ref)), m


def test_resample_on_fewer_rows_is_exact():
    """What the walk relies on: resampling the first T+1 rows of a polyline that only repeats
    its last vertex afterwards gives the result on all H*W + 1 rows."""
    rng = np.random.default_rng(5)
    B, M = 256, G.rows * G.cols + 1
    n = rng.integers(2, T_CELLS + 2, B)
    verts = np.cumsum(rng.uniform(-0.3, 0.3, (B, M, 2)).astype(np.float32), axis=1)
    idx = np.minimum(np.arange(M)[None, :], (n - 1)[:, None])
    verts = np.take_along_axis(verts, idx[..., None], axis=1)
    ref = jax.jit(lambda v: resample(v, 12))(verts)
    got = jax.jit(lambda v: resample(v, 12))(verts[:, :T_CELLS + 1])
    assert np.array_equal(np.asarray(ref), np.asarray(got))
