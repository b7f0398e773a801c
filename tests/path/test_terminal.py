"""Relaxation from a terminal cost and the descent that stops (path/terminal.py): against
the heapq reference extended to terminal costs, the batch rule bit for bit against the
plain vmapped loop, the pinned special case against distance_to_target / the greedy descent, and
edge cases under debug_nans."""
from __future__ import annotations

import hypothesis.extra.numpy as hnp
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pfmap_jax import path as sp
from pfmap_jax.path import reference as ref
from pfmap_jax.path import terminal as tm

import strategies  # tests/strategies.py
from strategies import SMALL_SHAPES

CELL = 0.2
relax = jax.jit(lambda c, t: tm.relax_from(c, t, cell=CELL))


@st.composite
def cases(draw):
    h, w = draw(st.sampled_from(SMALL_SHAPES))
    weights = draw(strategies.weights(h, w))
    passable = draw(strategies.passable(h, w, (0.0, 0.3)))
    term = draw(hnp.arrays(np.float32, (h, w), elements=st.floats(0, 5, width=32)))
    no_stop = draw(hnp.arrays(np.float64, (h, w), elements=st.floats(0, 1))) < draw(st.sampled_from([0.0, 0.5, 0.9]))
    return weights, passable, np.where(no_stop, np.inf, term).astype(np.float32)


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cases())
def test_matches_the_terminal_dijkstra(case):
    weights, passable, term = case
    cost = sp.cell_cost(jnp.asarray(weights), jnp.asarray(passable), jnp.asarray(1.0))
    v, it = relax(cost, jnp.asarray(term))
    want = ref.dijkstra_from_terminal(ref.cell_cost_np(weights, passable), term, CELL)
    v = np.asarray(v)
    np.testing.assert_array_equal(np.isinf(v), np.isinf(want))
    fin = np.isfinite(want)
    np.testing.assert_allclose(v[fin], want[fin], rtol=1e-5, atol=1e-6)
    assert 1 <= int(it) <= weights.size


def _maps(rng, B, h=35, w=19):
    weights = rng.normal(5, 15, (B, h, w)).astype(np.float32)
    passable = rng.random((B, h, w)) > 0.1
    passable[: B // 4, 10:12, :15] = False  # walls
    cost = jax.vmap(lambda a, b: sp.cell_cost(a, b, jnp.asarray(1.0)))(jnp.asarray(weights), jnp.asarray(passable))
    ci = (np.arange(h) + 0.5)[None, :, None]
    cj = (np.arange(w) + 0.5)[None, None, :]
    di, dj = rng.uniform(0, h, (B, 1, 1)), rng.uniform(0, w, (B, 1, 1))
    bowl = (rng.uniform(1, 40, (B, 1, 1)) * ((ci - di) ** 2 + (cj - dj) ** 2) * 0.04).astype(np.float32)
    init = np.where(passable, bowl, np.inf).astype(np.float32)
    init[-3:] = np.inf  # nothing reachable
    return cost, jnp.asarray(init)


@pytest.mark.parametrize("sub_block", [4, 128])
def test_batch_rule_is_the_plain_loop_bit_for_bit(sub_block):
    cost, init = _maps(np.random.default_rng(0), 37)
    fast = jax.jit(jax.vmap(lambda c, t: tm.relax_from(c, t, cell=CELL, sub_block=sub_block)))(cost, init)
    plain = jax.jit(jax.vmap(lambda c, t: tm.relax_from_one(c, t, CELL)))(cost, init)
    np.testing.assert_array_equal(np.asarray(fast[0]), np.asarray(plain[0]))
    np.testing.assert_array_equal(np.asarray(fast[1]), np.asarray(plain[1]))
    assert int(np.asarray(plain[1]).max()) > 5
    # a NaN terminal cost takes the plain loop inside the batch rule: still the same bits
    bad = init.at[0, 0, 0].set(jnp.nan)
    fast = jax.jit(jax.vmap(lambda c, t: tm.relax_from(c, t, cell=CELL, sub_block=sub_block)))(cost, bad)
    plain = jax.jit(jax.vmap(lambda c, t: tm.relax_from_one(c, t, CELL)))(cost, bad)
    np.testing.assert_array_equal(np.asarray(fast[0]), np.asarray(plain[0]))


def test_pinned_terminal_is_distance_to_target_and_the_greedy_descent():
    cost, _ = _maps(np.random.default_rng(1), 16)
    rng = np.random.default_rng(2)
    tgt = jnp.asarray(np.stack([rng.integers(0, 35, 16), rng.integers(0, 19, 16)], 1), jnp.int32)
    start = jnp.asarray(np.stack([rng.integers(0, 35, 16), rng.integers(0, 19, 16)], 1), jnp.int32)
    init = jax.vmap(lambda t: jnp.where((jnp.arange(35)[:, None] == t[0]) & (jnp.arange(19)[None] == t[1]),
                                        0.0, jnp.inf))(tgt)
    v, it = jax.jit(jax.vmap(lambda c, t: tm.relax_from(c, t, cell=CELL)))(cost, init)
    d, it2 = jax.jit(jax.vmap(lambda c, t: sp.distance_to_target(c, t)))(cost, tgt)
    np.testing.assert_array_equal(np.asarray(v), np.asarray(d))
    np.testing.assert_array_equal(np.asarray(it), np.asarray(it2))
    des = jax.jit(jax.vmap(lambda a, c, t, s: tm.descend(a, c, t, s, cell=CELL, n_max=35 * 19)))(v, cost, init, start)
    cells, length, reached = jax.jit(sp.cell_path)(d, cost, start, tgt)
    for b in range(16):
        if bool(reached[b]):
            n = int(length[b])
            assert int(des.length[b]) == n
            np.testing.assert_array_equal(np.asarray(des.cells[b, :n]), np.asarray(cells[b, :n]))


def test_descent_ends_where_path_plus_terminal_is_least():
    cost, init = _maps(np.random.default_rng(3), 24)
    v, _ = jax.jit(jax.vmap(lambda c, t: tm.relax_from(c, t, cell=CELL)))(cost, init)
    start = jnp.tile(jnp.array([[0, 9]], jnp.int32), (24, 1))
    des = jax.jit(jax.vmap(lambda a, c, t, s: tm.descend(a, c, t, s, cell=CELL, n_max=200)))(v, cost, init, start)
    checked = 0
    for b in range(24):
        c_np = np.asarray(cost[b], np.float64)
        want = ref.dijkstra_from_terminal(c_np, np.asarray(init[b]), CELL)[0, 9]
        if not np.isfinite(want) or not np.isfinite(c_np[0, 9]):
            assert not np.isfinite(want) or int(des.length[b]) >= 1
            continue
        n = int(des.length[b])
        cells = np.asarray(des.cells[b, :n])
        assert not bool(des.truncated[b])
        if n > 1:
            assert np.all(np.abs(np.diff(cells, axis=0)).max(axis=1) == 1)
        end = cells[-1]
        got = ref.path_cost(cells, c_np, CELL) + float(init[b][end[0], end[1]])
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
        checked += 1
    assert checked >= 10


def test_edge_cases_never_nan():
    h, w = 35, 19
    with jax.debug_nans(True):
        cost = jnp.full((h, w), jnp.inf)  # every cell blocked
        v, it = relax(cost, jnp.full((h, w), jnp.inf))
        assert np.isinf(np.asarray(v)).all() and int(it) == 1
        d = tm.descend(v, cost, jnp.full((h, w), jnp.inf), jnp.array([0, 9]), cell=CELL, n_max=8)
        assert int(d.length) == 1 and not bool(d.truncated)
        cost = jnp.full((h, w), 0.5).at[0, 9].set(jnp.inf)  # blocked start: it may still leave
        init = jnp.zeros((h, w)).at[0, 9].set(jnp.inf) + 1.0
        v, _ = relax(cost, init)
        assert np.isfinite(np.asarray(v)).all()
        flat = jnp.full((h, w), 0.5)
        v, _ = relax(flat, jnp.zeros((h, w)))  # stopping everywhere is free: nobody moves
        d = tm.descend(v, flat, jnp.zeros((h, w)), jnp.array([3, 4]), cell=CELL, n_max=8)
        assert int(d.length) == 1
