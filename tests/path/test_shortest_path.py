"""Hard shortest path: against the heapq Dijkstra reference, batching, edge cases, walking."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from pfmap_jax import path as sp
from pfmap_jax.grid import GridConfig
from pfmap_jax.path import reference as ref
from pfmap_jax.path import relax
from pfmap_jax.path.walk import padded_index, walk_cells
from strategies import grids

GRID = GridConfig()
CELL = GRID.cell


def _cell_path(dist, cost, start, target):
    """``sp.cell_path`` of one grid: (cells [H*W, 2], length [], reached [])."""
    out = sp.cell_path(jnp.asarray(dist)[None], jnp.asarray(cost)[None], jnp.asarray(start)[None],
                       jnp.asarray(target)[None], cell=CELL)
    return tuple(x[0] for x in out)


def _walk(cells, n, start_xy, end_xy, grid, p):
    """``walk_cells`` of one (i, j) cell path: [p, 2]."""
    cells = np.asarray(cells)
    pos = padded_index(cells[:, 0], cells[:, 1], grid.cols)[None]
    one = lambda x: jnp.asarray(x, jnp.float32)[None]  # noqa: E731
    return walk_cells(jnp.asarray(pos), jnp.asarray([n]), one(start_xy), one(end_xy), grid, p)[0]


def _check_path(cells, length, reached, dist, cost_np, start, target):
    cells = np.asarray(cells)[: int(length)]
    assert tuple(cells[0]) == tuple(start)
    if not reached:
        assert int(length) == 1
        return
    assert tuple(cells[-1]) == tuple(target)
    steps = np.abs(np.diff(cells, axis=0))
    assert np.all(steps.max(axis=1) == 1), "path must be 8-connected without stays"
    assert np.all(np.isfinite(cost_np[cells[1:, 0], cells[1:, 1]])), "entered impassable cell"
    assert len({tuple(c) for c in cells}) == len(cells), "path revisits a cell"
    np.testing.assert_allclose(
        ref.path_cost(cells, cost_np, CELL), dist[start], rtol=1e-5, atol=1e-6
    )


def test_cell_cost_transform():
    w = jnp.array([-jnp.inf, -50.0, -10.0, 0.0, 5.0, 35.0, 100.0, jnp.inf, jnp.nan])
    passable = jnp.ones(w.shape, bool).at[3].set(False)
    c = np.asarray(sp.cell_cost(w, passable, jnp.asarray(1.0)))
    np.testing.assert_allclose(c, ref.cell_cost_np(np.asarray(w), np.asarray(passable)), rtol=1e-6)
    assert np.isinf(c[[0, 3, 8]]).all() and (c[[0, 3, 8]] > 0).all()
    finite = c[[1, 2, 4, 5, 6, 7]]
    assert np.all(np.diff(finite) < 0), "cost must fall strictly as the weight rises"
    assert np.all(finite >= sp.DEFAULT_FLOOR) and c[7] == pytest.approx(sp.DEFAULT_FLOOR)
    g = jax.grad(lambda s: jnp.sum(jnp.where(jnp.isfinite(c), sp.cell_cost(w, passable, s), 0.0)))(1.0)
    assert np.isfinite(g) and g > 0


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(grids())
def test_matches_dijkstra_reference(case):
    weights, passable, start, target, scale = case
    cost = sp.cell_cost(jnp.asarray(weights), jnp.asarray(passable), jnp.asarray(scale))
    cost_np = ref.cell_cost_np(weights, passable, scale)
    np.testing.assert_allclose(np.asarray(cost), cost_np, rtol=1e-6)
    dist, iters = sp.distance_to_target(cost, jnp.array(target))
    dist = np.asarray(dist)
    want = ref.dijkstra_to_target(cost_np, target, CELL)
    np.testing.assert_array_equal(np.isinf(dist), np.isinf(want))
    fin = np.isfinite(want)
    np.testing.assert_allclose(dist[fin], want[fin], rtol=1e-5, atol=1e-6)
    h, w = weights.shape
    assert 1 <= int(iters) <= h * w
    # Converged: one more sweep changes nothing.
    np.testing.assert_array_equal(np.asarray(sp.relax_once(jnp.asarray(dist), cost, CELL)), dist)
    cells, length, reached = _cell_path(dist, cost, start, target)
    assert bool(reached) == (np.isfinite(want[start]) and np.isfinite(cost_np[start]))
    _check_path(cells, length, bool(reached), want, cost_np, start, target)
    if reached:
        assert int(iters) >= int(length) - 1  # the path's edges need that many sweeps


def _wall_case():
    """Full 35 x 18 grid: a wall across x = 3 m with one gap at the far left."""
    rng = np.random.default_rng(0)
    weights = rng.uniform(-10, 40, GRID.shape).astype(np.float32)
    passable = np.ones(GRID.shape, bool)
    passable[15, 2:] = False
    weights[20:24, 5:8] = -np.inf
    return weights, passable


def test_full_grid_wall_against_reference():
    weights, passable = _wall_case()
    start_xy, target_xy = np.array([0.0, 0.0]), np.array([6.5, 1.5])
    si, sj, _ = GRID.cell_of(jnp.asarray(start_xy))
    ti, tj, _ = GRID.cell_of(jnp.asarray(target_xy))
    start, target = (int(si), int(sj)), (int(ti), int(tj))
    weights[target] = np.inf  # the destination term
    cost = sp.cell_cost(jnp.asarray(weights), jnp.asarray(passable), jnp.asarray(1.0))
    cost_np = ref.cell_cost_np(weights, passable)
    dist, iters = sp.distance_to_target(cost, jnp.array(target))
    want = ref.dijkstra_to_target(cost_np, target, CELL)
    np.testing.assert_array_equal(np.isinf(np.asarray(dist)), np.isinf(want))
    fin = np.isfinite(want)
    np.testing.assert_allclose(np.asarray(dist)[fin], want[fin], rtol=1e-5)
    assert int(iters) < GRID.rows * GRID.cols
    cells, length, reached = _cell_path(dist, cost, start, target)
    assert bool(reached)
    _check_path(cells, length, True, want, cost_np, start, target)
    assert (15, 0) in {tuple(c) for c in np.asarray(cells)[: int(length)]} or (
        15, 1) in {tuple(c) for c in np.asarray(cells)[: int(length)]}, "must pass the gap"
    res = sp.shortest_path_predict(jnp.asarray(weights), jnp.asarray(passable), start_xy, target_xy, GRID, 12)
    assert bool(res.reached) and int(res.iterations) == int(iters)
    np.testing.assert_allclose(np.asarray(res.traj[-1]), target_xy, atol=0)


def test_batch_independence():
    """Different obstacle masks per element: each batched row equals its unbatched result."""
    rng = np.random.default_rng(1)
    b = 4
    weights = rng.uniform(-20, 60, (b,) + GRID.shape).astype(np.float32)
    passable = rng.uniform(size=(b,) + GRID.shape) > np.array([0.0, 0.15, 0.3, 0.45])[:, None, None]
    passable[3, 8:12, 5:14] = False
    start = np.array([[0.0, 0.0], [0.1, -0.3], [0.0, 0.0], [0.0, 0.0]], np.float32)
    target = np.array([[6.0, 1.0], [4.0, -1.5], [6.8, 0.0], [2.0, 0.0]], np.float32)
    # Element 3's target is boxed in by obstacles: unreachable.
    passable[3, 9:12, 8:11] = False
    passable[3, 10, 9] = True
    out = jax.jit(lambda *a: sp.shortest_paths(*a, GRID, 8, jnp.asarray(1.0)))(
        jnp.asarray(weights), jnp.asarray(passable), jnp.asarray(start), jnp.asarray(target))
    assert out.traj.shape == (b, 8, 2) and out.reached.shape == (b,)
    for k in range(b):
        one = sp.shortest_path_predict(weights[k], passable[k], start[k], target[k], GRID, 8, 1.0)
        np.testing.assert_array_equal(np.asarray(out.traj[k]), np.asarray(one.traj))
        assert bool(out.reached[k]) == bool(one.reached)
        assert int(out.iterations[k]) == int(one.iterations)
    assert not bool(out.reached[3]) and bool(out.reached[0])
    assert len({int(i) for i in out.iterations}) > 1  # per-element convergence counts


def test_no_nan_with_infinite_weights_and_unreachable_fallback():
    weights, passable = _wall_case()
    start_xy, target_xy = np.array([0.0, 0.0]), np.array([5.0, -1.0])
    ti, tj, _ = GRID.cell_of(jnp.asarray(target_xy))
    weights[int(ti), int(tj)] = np.inf
    w_closed = weights.copy()
    w_closed[15, :] = -np.inf  # close the gap: target unreachable
    with jax.debug_nans(True):
        ok = sp.shortest_path_predict(jnp.asarray(weights), jnp.asarray(passable), start_xy, target_xy, GRID, 8)
        bad = sp.shortest_path_predict(jnp.asarray(w_closed), jnp.asarray(passable), start_xy, target_xy, GRID, 8)
    assert bool(ok.reached) and np.isfinite(np.asarray(ok.traj)).all()
    assert not bool(bad.reached)
    line = start_xy + (np.arange(1, 9)[:, None] / 8) * (target_xy - start_xy)
    np.testing.assert_allclose(np.asarray(bad.traj), line, atol=1e-6)


def test_impassable_start_is_not_reached():
    weights = np.full(GRID.shape, 5.0, np.float32)
    si, sj, _ = GRID.cell_of(jnp.zeros(2))
    weights[int(si), int(sj)] = -np.inf
    res = sp.shortest_path_predict(jnp.asarray(weights), jnp.ones(GRID.shape, bool), np.zeros(2), np.array([3.0, 0.5]), GRID, 8)
    assert not bool(res.reached) and np.isfinite(np.asarray(res.traj)).all()


def test_walk_exact_ends_and_uniform_spacing():
    # An L-shaped path: up column 9 then along row 6.
    cells = [(i, 9) for i in range(0, 7)] + [(6, j) for j in range(10, 15)]
    n = len(cells)
    buf = np.array(cells + [cells[-1]] * 20, np.int32)
    start_xy, end_xy = np.array([0.05, 0.02]), np.array([1.33, 1.07])
    traj = np.asarray(_walk(buf, n, start_xy, end_xy, GRID, 12))
    centres = np.asarray(GRID.centre_of(np.array(cells)[:, 0], np.array(cells)[:, 1]))
    verts = np.concatenate([start_xy[None], centres[1:-1], end_xy[None]])
    np.testing.assert_allclose(traj, ref.resample_np(verts, 12), atol=1e-5)
    np.testing.assert_array_equal(traj[-1], end_xy.astype(np.float32))
    # Uniform arc-length spacing on a straight path is uniform Euclidean spacing.
    straight = np.array([(i, 9) for i in range(10)] + [(9, 9)] * 5, np.int32)
    tr = np.asarray(_walk(straight, 10, np.array([0.0, 0.1]), np.array([1.95, 0.1]), GRID, 8))
    pts = np.concatenate([[[0.0, 0.1]], tr])
    gaps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    np.testing.assert_allclose(gaps, gaps.mean(), rtol=1e-5)


def test_walk_zero_length_and_single_cell():
    buf = np.tile(np.array([[0, 9]], np.int32), (5, 1))
    z = np.asarray(_walk(buf, 1, np.array([0.03, 0.04]), np.array([0.03, 0.04]), GRID, 8))
    np.testing.assert_allclose(z, np.tile([0.03, 0.04], (8, 1)), atol=0)
    assert np.isfinite(z).all()
    one = np.asarray(_walk(buf, 1, np.array([0.0, 0.0]), np.array([0.1, 0.1]), GRID, 4))
    np.testing.assert_allclose(one, np.outer(np.arange(1, 5) / 4, [0.1, 0.1]), atol=1e-7)


@pytest.mark.slow
def test_same_without_jit():
    small = GridConfig(length=2.0, width=1.2)  # 10 x 6
    rng = np.random.default_rng(5)
    weights = rng.uniform(-10, 40, small.shape).astype(np.float32)
    weights[5, 1:] = -np.inf
    args = (jnp.asarray(weights), jnp.ones(small.shape, bool), np.zeros(2), np.array([1.9, 0.3]))
    jitted = sp.shortest_path_predict(*args, small, 8)
    with jax.disable_jit():
        plain = sp.shortest_path_predict(*args, small, 8)
    assert bool(plain.reached)
    np.testing.assert_allclose(np.asarray(plain.traj), np.asarray(jitted.traj), atol=1e-6)
    assert int(plain.iterations) == int(jitted.iterations)


def _plain_vmapped(cost, target):
    """The single-grid while_loop vmapped by JAX's own rule (no custom batch rule)."""
    return jax.jit(jax.vmap(lambda c, t: relax.distance_one(c, t, CELL)))(cost, target)


def test_batch_rule_bit_equal_with_walled_in_targets():
    """The two-phase batch rule (unchecked sweeps up to the radius bound, then checked ones,
    and a recount where walls break the bound) against the plain vmapped loop: same
    distances bit for bit and the same sweep counts, over several sub-blocks."""
    rng = np.random.default_rng(7)
    b = 2 * relax.SUB_BLOCK + 37  # three sub-blocks, the last one padded
    h, w = GRID.shape
    weights = rng.uniform(-40, 80, (b, h, w)).astype(np.float32)
    passable = rng.uniform(size=(b, h, w)) > rng.choice([0.0, 0.1, 0.3], size=b)[:, None, None]
    target = np.stack([rng.integers(0, h, b), rng.integers(0, w, b)], axis=1).astype(np.int32)
    # A third of the grids: the target walled in by a ring of impassable cells, so the
    # grid converges in a few sweeps although its radius is large (the recount path).
    walled = rng.uniform(size=b) < 0.33
    for k in np.flatnonzero(walled):
        ti, tj = np.clip(target[k], 2, [h - 3, w - 3])
        target[k] = (ti, tj)
        passable[k, ti - 2:ti + 3, tj - 2:tj + 3] = False
        passable[k, ti - 1:ti + 2, tj - 1:tj + 2] = True
    cost = jax.vmap(lambda wt, ok: sp.cell_cost(wt, ok, 1.0))(jnp.asarray(weights), jnp.asarray(passable))
    plain_d, plain_it = _plain_vmapped(cost, jnp.asarray(target))
    for sub_block in (relax.SUB_BLOCK, 48):  # the default and a smaller one (more, ragged sub-blocks)
        dist, it = jax.jit(jax.vmap(lambda c, t: sp.distance_to_target(c, t, cell=CELL, sub_block=sub_block)))(
            cost, jnp.asarray(target))
        np.testing.assert_array_equal(np.asarray(dist), np.asarray(plain_d))
        np.testing.assert_array_equal(np.asarray(it), np.asarray(plain_it))
    it = np.asarray(it)
    radius = np.maximum(np.maximum(target[:, 0], h - 1 - target[:, 0]), np.maximum(target[:, 1], w - 1 - target[:, 1]))
    assert np.any(it[walled] <= radius[walled])  # the radius bound really is broken here
    # walled: only the 5 x 5 block (the ring may be left, not entered) is reachable
    assert np.all(np.isfinite(np.asarray(dist)[walled]).sum(axis=(1, 2)) <= 25)
    # against the independent reference on a few grids of each kind
    for k in list(np.flatnonzero(walled)[:3]) + list(np.flatnonzero(~walled)[:3]):
        want = ref.dijkstra_to_target(np.asarray(cost[k]), target[k], cell=CELL)
        got = np.asarray(dist[k])
        assert np.array_equal(np.isfinite(want), np.isfinite(got))
        np.testing.assert_allclose(got[np.isfinite(got)], want[np.isfinite(want)], rtol=1e-5)
