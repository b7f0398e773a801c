"""Chunked, threaded host execution: same arrays as one call, in order, whatever the chunking."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pfmap_jax import path as sp
from pfmap_jax.grid import GridConfig
from pfmap_jax.threads import default_workers, map_chunks

CALLS = []


@jax.jit
def _affine(tree):
    x, y = tree
    return {"s": x * 2.0 + y[:, None], "n": jnp.sum(x, axis=1)}


def _shapes_seen(fn):
    def wrapped(tree):
        CALLS.append(jax.tree.leaves(tree)[0].shape[0])
        return fn(tree)
    return wrapped


@pytest.mark.parametrize("chunk,workers", [(1, 2), (3, 1), (3, 2), (4, 3), (64, 2)])
def test_map_chunks_equals_one_call(chunk, workers):
    rng = np.random.default_rng(0)
    x = rng.normal(size=(10, 5)).astype(np.float32)
    y = rng.normal(size=10).astype(np.float32)
    CALLS.clear()
    got = map_chunks(_shapes_seen(_affine), (x, y), chunk, workers)
    want = _affine((x, y))
    np.testing.assert_array_equal(got["s"], np.asarray(want["s"]))
    np.testing.assert_array_equal(got["n"], np.asarray(want["n"]))
    assert got["s"].shape == (10, 5)  # padding rows are cut
    assert set(CALLS) == {chunk}  # every call has the static chunk shape (compiles once)
    assert len(CALLS) == -(-10 // chunk)


def test_map_chunks_rejects_empty():
    with pytest.raises(ValueError, match="empty batch"):
        map_chunks(_affine, (np.zeros((0, 5), np.float32), np.zeros(0, np.float32)), 4, 2)


def test_default_workers_is_positive():
    assert default_workers() >= 1


def test_relax_batch_equals_vmapped_relaxation():
    grid = GridConfig()
    rng = np.random.default_rng(3)
    b = 50
    weights = rng.uniform(-40, 80, (b,) + grid.shape).astype(np.float32)
    passable = rng.uniform(size=(b,) + grid.shape) > 0.1
    cost = np.asarray(jax.vmap(lambda w, ok: sp.cell_cost(w, ok, 1.0))(jnp.asarray(weights), jnp.asarray(passable)))
    target = np.stack([rng.integers(0, grid.shape[0], b), rng.integers(0, grid.shape[1], b)], 1).astype(np.int32)
    want_d, want_it = jax.vmap(lambda c, t: sp.distance_to_target(c, t, cell=grid.cell))(cost, target)
    for workers, chunk in [(1, None), (2, None), (3, 16)]:
        d, it = sp.relax_batch(cost, target, cell=grid.cell, workers=workers, chunk=chunk)
        np.testing.assert_array_equal(d, np.asarray(want_d))
        np.testing.assert_array_equal(it, np.asarray(want_it))


def test_workers_option_parsing():
    from pfmap_jax.errors import DataError
    from pfmap_jax.methods.options import resolve

    assert resolve("pfmap", ())["workers"] is None
    assert resolve("pfmap", (("workers", "3"),))["workers"] == 3
    for bad in ("0", "-2", "two", "1.5"):
        with pytest.raises(DataError, match="workers=.*expected integer in 1..1024"):
            resolve("pfmap", (("workers", bad),))


@pytest.mark.parametrize("n,workers", [(0, 2), (1, 2), (5, 1), (5, 2), (5, 3), (7, 16)])
def test_run_split_keeps_order_and_covers_every_item_once(n, workers):
    import threading

    from pfmap_jax.threads import run_split

    seen, threads_used = [], set()

    def work(run):
        threads_used.add(threading.get_ident())
        seen.extend(run)
        return [10 * x for x in run]

    assert run_split(list(range(n)), work, workers) == [10 * x for x in range(n)]
    assert sorted(seen) == list(range(n))
    assert len(threads_used) <= max(1, min(workers, n))
