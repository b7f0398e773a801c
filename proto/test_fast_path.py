"""fast_path against the package's path stage and predictor, bit for bit (np.array_equal).

Run: ``PYTHONPATH=<worktree> pytest -q proto/test_fast_path.py``. References: ``extract_path``
+ ``walk_path`` (pfmap) and ``extract_path`` + ``shortcut_walk`` (pfmap_plus) vmapped, and
``model.predict_chunk`` in the shipped chunks of 1024 for the whole per-query part.
"""
from __future__ import annotations

import functools
import os
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))

import data  # noqa: E402
import fast_path as FP  # noqa: E402
from pfmap_jax.grid import GridConfig  # noqa: E402
from pfmap_jax.model import predict_chunk, query_map  # noqa: E402
from pfmap_jax.shortest_path import cell_cost, distance_to_target, resample_polyline  # noqa: E402
from pfmap_jax.threads import map_chunks  # noqa: E402

G = GridConfig()


@functools.partial(jax.jit, static_argnames=("cfg",))
def _stage_inputs(params, cfg, q, cand, cand_mask):
    """Old map + cost + relaxation: the dist/cost maps the path stage reads."""
    mcfg = cfg.map
    dest, fm = jax.vmap(lambda qq, c, m: query_map(params, mcfg, qq, c, m))(q, cand, cand_mask)
    cost = jax.vmap(lambda w, ok: cell_cost(w, ok, params.cost_scale, temperature=cfg.cost_temperature,
                                            floor=cfg.cost_floor))(fm.weights, fm.passable)
    dist, _ = jax.vmap(lambda c, t: distance_to_target(c, t, cell=mcfg.grid.cell))(cost, fm.target_ij)
    return dist, cost, q["obs"][:, -1], dest


@functools.partial(jax.jit, static_argnames=("shortcut",))
def _old_path(dist, cost, start, dest, shortcut):
    f = FP._old_shortcut_paths if shortcut else FP._old_paths
    return f(dist, cost, start, dest, G, 12)


@functools.partial(jax.jit, static_argnames=("shortcut",))
def _new_path(dist, cost, start, dest, shortcut):
    f = FP.fast_shortcut_paths if shortcut else FP.fast_paths
    return f(dist, cost, start, dest, G, 12)


def _assert_rows_equal(a, b, what):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape and a.dtype == b.dtype, what
    if not np.array_equal(a, b):
        rows = int((a != b).reshape(a.shape[0], -1).any(axis=1).sum())
        raise AssertionError(f"{what}: {rows} of {a.shape[0]} rows differ, max |diff| "
                             f"{float(np.nanmax(np.abs(a.astype(float) - b.astype(float)))):.3g}")


@pytest.mark.parametrize("method", data.METHODS)
@pytest.mark.parametrize("scene", data.SCENES)
def test_path_stage_bit_identical(scene, method):
    d = data.load(scene, method)
    params = jax.tree.map(jnp.asarray, d["params"])
    cfg = d["cfg"]
    shortcut = cfg.path_smoothing == "shortcut"
    tree = (d["q"], d["cand"], d["cand_mask"])
    ins = map_chunks(lambda a: _stage_inputs(params, cfg, *a), tree, 1024, 1)
    old = map_chunks(lambda a: _old_path(*a, shortcut), ins, 1024, 1)
    new = map_chunks(lambda a: _new_path(*a, shortcut), ins, 1024, 1)
    _assert_rows_equal(old[0], new[0], "traj")
    _assert_rows_equal(old[1], new[1], "reached")


@pytest.mark.parametrize("method", data.METHODS)
@pytest.mark.parametrize("scene", data.SCENES)
def test_predict_chunk_bit_identical(scene, method):
    """The whole per-query jitted part: traj, dest, reached, target_inside, iterations."""
    d = data.load(scene, method)
    params = jax.tree.map(jnp.asarray, d["params"])
    cfg = d["cfg"]
    tree = (d["q"], d["cand"], d["cand_mask"])
    old = map_chunks(lambda a: predict_chunk(params, cfg, *a), tree, cfg.chunk, 1)
    new = map_chunks(lambda a: FP.fast_predict_chunk(params, cfg, *a), tree, cfg.chunk, 1)
    for name, a, b in zip(old._fields, old, new):
        _assert_rows_equal(a, b, name)


# ----------------------------------------------------------------------------- edge cases


def _synthetic(n=64, seed=0):
    """Cost maps with walls (long detours, unreachable targets, blocked starts) and their
    converged distances."""
    rng = np.random.default_rng(seed)
    h, w = G.shape
    cost = rng.uniform(0.05, 2.0, (n, h, w)).astype(np.float32)
    for b in range(n):
        kind = b % 4
        if kind == 0:  # serpentine: walls across the grid with alternating gaps (> 64 cells)
            for r in range(3, h - 1, 4):
                cost[b, r, :] = np.inf
                cost[b, r, (w - 1) if (r // 4) % 2 == 0 else 0] = 1.0
        elif kind == 1:  # target walled off
            cost[b, 20, :] = np.inf
        elif kind == 2:  # start cell blocked
            cost[b, 0, 9] = np.inf
        # kind 3: open field
    target = np.stack([np.full(n, h - 1), rng.integers(0, w, n)], 1).astype(np.int32)
    target[1::4, 0] = h - 2
    cj = jnp.asarray(cost)
    dist, _ = jax.jit(jax.vmap(lambda c, t: distance_to_target(c, t, cell=G.cell)))(cj, jnp.asarray(target))
    start = np.zeros((n, 2), np.float32)  # the agent: cell (0, 9)
    dest = np.stack([G.x_min + (target[:, 0] + 0.5) * G.cell, G.y_min + (target[:, 1] + 0.5) * G.cell], 1)
    return dist, cj, jnp.asarray(start), jnp.asarray(dest.astype(np.float32))


@pytest.mark.parametrize("shortcut", [False, True])
def test_fallback_long_unreachable_blocked(shortcut):
    """Paths longer than T_CELLS take the old kernels for the batch; unreachable targets and
    blocked starts give the straight-line fallback; both are still bit-identical."""
    dist, cost, start, dest = _synthetic()
    cells, length, reached, fallback = jax.jit(lambda *a: FP.descend(*a, G))(dist, cost, start, dest)
    assert bool(fallback)  # the serpentine rows are longer than 64 cells
    old = _old_path(dist, cost, start, dest, shortcut)
    new = _new_path(dist, cost, start, dest, shortcut)
    _assert_rows_equal(old[0], new[0], "traj")
    _assert_rows_equal(old[1], new[1], "reached")
    # without the long rows the fast path runs, on unreachable and blocked rows too
    keep = np.arange(dist.shape[0]) % 4 != 0
    sub = [jnp.asarray(np.asarray(x)[keep]) for x in (dist, cost, start, dest)]
    assert not bool(jax.jit(lambda *a: FP.descend(*a, G)[3])(*sub))
    old = _old_path(*sub, shortcut)
    new = _new_path(*sub, shortcut)
    _assert_rows_equal(old[0], new[0], "traj")
    _assert_rows_equal(old[1], new[1], "reached")
    assert not np.all(np.asarray(new[1]))  # some rows unreached


def test_lower_bound_is_searchsorted():
    rng = np.random.default_rng(4)
    for m in (2, 3, 17, 65, 97):
        s = np.sort(rng.integers(0, 6, (200, m)).astype(np.float32), axis=1)  # ties
        t = rng.uniform(-1, 7, (200, 12)).astype(np.float32)
        t[:, :min(3, m)] = s[:, :3]  # exactly on entries
        got = jax.jit(jax.vmap(FP.lower_bound))(s, t)
        ref = jax.vmap(lambda a, b: jnp.searchsorted(a, b, side="left"))(s, t)
        assert np.array_equal(np.asarray(got), np.asarray(ref)), m


def test_resample_on_fewer_rows_is_exact():
    """The property the walk relies on: resampling the first T+1 rows of a polyline that only
    repeats its last vertex afterwards gives the old result on all H*W + 1 rows."""
    rng = np.random.default_rng(5)
    B, M = 256, 631
    n = rng.integers(2, 66, B)
    verts = np.cumsum(rng.uniform(-0.3, 0.3, (B, M, 2)).astype(np.float32), axis=1)
    idx = np.minimum(np.arange(M)[None, :], (n - 1)[:, None])
    verts = np.take_along_axis(verts, idx[..., None], axis=1)
    ref = jax.jit(jax.vmap(lambda v: resample_polyline(v, 12)))(verts)
    got = jax.jit(lambda v: FP.resample(v, 12))(verts[:, :65])
    assert np.array_equal(np.asarray(ref), np.asarray(got))
