"""Gauss-Seidel fast sweeping: against the heapq Dijkstra reference, unreachable cells, batching."""
from __future__ import annotations

import hypothesis.extra.numpy as hnp
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pfmap_jax import path as sp
from pfmap_jax.grid import GridConfig
from pfmap_jax.path import reference as ref
from pfmap_jax.path.sweeping import sweeping_distance_to_target

GRID = GridConfig()
CELL = GRID.cell
FULL = tuple(GRID.shape)  # (35, 18)
# fixed shapes so hypothesis does not recompile for every example
SHAPES = [(1, 5), (4, 1), (3, 4), (6, 3), (7, 6), FULL]


@st.composite
def grids(draw):
    h, w = draw(st.sampled_from(SHAPES))
    weights = draw(hnp.arrays(np.float32, (h, w), elements=st.floats(-50, 100, width=32)))
    p_block = draw(st.sampled_from([0.0, 0.2, 0.4, 0.6]))
    blocked = draw(hnp.arrays(np.float64, (h, w), elements=st.floats(0, 1))) < p_block
    target = (draw(st.integers(0, h - 1)), draw(st.integers(0, w - 1)))
    scale = draw(st.sampled_from([0.3, 1.0, 4.0]))
    return weights, ~blocked, target, scale


def _assert_same(got, want):
    got, want = np.asarray(got, np.float64), np.asarray(want, np.float64)
    np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
    fin = np.isfinite(want)
    np.testing.assert_allclose(got[fin], want[fin], rtol=1e-5, atol=0)


def _maze(h, w, rng, p=0.35):
    weights = rng.uniform(-50, 100, (h, w)).astype(np.float32)
    passable = rng.uniform(size=(h, w)) >= p
    return weights, passable


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(grids())
def test_matches_dijkstra_reference(case):
    weights, passable, target, scale = case
    cost = sp.cell_cost(jnp.asarray(weights), jnp.asarray(passable), jnp.asarray(scale))
    dist, rounds = sweeping_distance_to_target(cost, jnp.array(target), cell=CELL)
    want = ref.dijkstra_to_target(ref.cell_cost_np(weights, passable, scale), target, CELL)
    _assert_same(dist, want)
    assert np.asarray(dist)[target] == 0.0
    assert 1 <= int(rounds) <= weights.size


def test_winding_corridor_needs_many_rounds():
    """A serpentine corridor: the path changes vertical direction many times, so one pass is not enough."""
    h, w = FULL
    passable = np.ones((h, w), bool)
    for k, i in enumerate(range(1, h, 2)):
        passable[i, :] = False  # walls on odd rows ...
        passable[i, (w - 1) if k % 2 == 0 else 0] = True  # ... with a gap at alternating ends
    weights = np.zeros((h, w), np.float32)
    cost = sp.cell_cost(jnp.asarray(weights), jnp.asarray(passable), jnp.asarray(1.0))
    cost_np = ref.cell_cost_np(weights, passable)
    for target in [(0, 0), (h - 1, w - 1), (16, 9)]:
        dist, rounds = sweeping_distance_to_target(cost, jnp.array(target), cell=CELL)
        _assert_same(dist, ref.dijkstra_to_target(cost_np, target, CELL))
    # the corridor is one long path from the target at the middle: a single downward +
    # upward round cannot settle it, the loop must keep going until nothing changes
    assert np.isfinite(np.asarray(dist)).all()
    assert int(rounds) > 2


def test_unreachable_cells_are_inf():
    h, w = FULL
    weights = np.zeros((h, w), np.float32)
    passable = np.ones((h, w), bool)
    passable[:, 7:9] = False  # a wall two cells thick cuts the grid (no diagonal leak)
    cost = sp.cell_cost(jnp.asarray(weights), jnp.asarray(passable), jnp.asarray(1.0))
    dist = np.asarray(sweeping_distance_to_target(cost, jnp.array((3, 2)), cell=CELL)[0])
    # wall cells cannot be entered; column 8 only borders the wall and the right half
    assert np.isinf(dist[:, 8:]).all()
    assert np.isfinite(dist[:, :8]).all()
    _assert_same(dist, ref.dijkstra_to_target(ref.cell_cost_np(weights, passable), (3, 2), CELL))
    # the target's own cell impassable: only the target itself is reachable... nothing enters it
    passable2 = passable.copy()
    passable2[3, 2] = False
    cost2 = sp.cell_cost(jnp.asarray(weights), jnp.asarray(passable2), jnp.asarray(1.0))
    d2 = np.asarray(sweeping_distance_to_target(cost2, jnp.array((3, 2)), cell=CELL)[0])
    _assert_same(d2, ref.dijkstra_to_target(ref.cell_cost_np(weights, passable2), (3, 2), CELL))


@pytest.mark.parametrize("sub_block", [4, 256])
def test_vmap_equals_per_grid(sub_block):
    rng = np.random.default_rng(0)
    h, w = FULL
    n = 13  # not a multiple of the sub-block: exercises the padding
    ws, ps = zip(*[_maze(h, w, rng, p) for p in rng.uniform(0, 0.5, n)])
    cost = jax.vmap(lambda a, b: sp.cell_cost(a, b, jnp.asarray(1.0)))(jnp.asarray(np.stack(ws)), jnp.asarray(np.stack(ps)))
    targets = jnp.asarray(np.stack([rng.integers(0, h, n), rng.integers(0, w, n)], 1), jnp.int32)
    f = jax.jit(jax.vmap(lambda c, t: sweeping_distance_to_target(c, t, cell=CELL, sub_block=sub_block)))
    d_b, r_b = f(cost, targets)
    for k in range(n):
        d1, r1 = sweeping_distance_to_target(cost[k], targets[k], cell=CELL)
        np.testing.assert_array_equal(np.asarray(d_b[k]), np.asarray(d1))
        assert int(r_b[k]) == int(r1)
        _assert_same(d1, ref.dijkstra_to_target(np.asarray(cost[k], np.float64), np.asarray(targets[k]), CELL))
    # unbatched target broadcast by the rule
    d_c, _ = jax.vmap(lambda c: sweeping_distance_to_target(c, targets[0], cell=CELL))(cost)
    np.testing.assert_array_equal(np.asarray(d_c[0]), np.asarray(d_b[0]))


def test_distances_dispatch():
    rng = np.random.default_rng(1)
    weights, passable = _maze(*FULL, rng)
    cost = sp.cell_cost(jnp.asarray(weights), jnp.asarray(passable), jnp.asarray(1.0))
    t = jnp.array((20, 5))
    dj, ij = sp.distances(cost, t, cell=CELL, method="jacobi")
    ds, rs = sp.distances(cost, t, cell=CELL, method="sweeping")
    d0, i0 = sp.distance_to_target(cost, t, cell=CELL)
    np.testing.assert_array_equal(np.asarray(dj), np.asarray(d0))
    assert int(ij) == int(i0)
    _assert_same(ds, dj)
    assert int(rs) < int(ij)
    with pytest.raises(ValueError):
        sp.distances(cost, t, cell=CELL, method="dijkstra")
