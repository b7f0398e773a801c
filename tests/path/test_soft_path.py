"""Soft (differentiable) path: soft -> hard as tau -> 0, bounds, gradients, no NaNs, batching."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pfmap_jax import path as sp
from pfmap_jax.path import soft as so
from pfmap_jax.grid import GridConfig

GRID = GridConfig()
TINY = GridConfig(length=1.0, width=0.8)  # 5 x 4


def _scene(seed, grid=GRID, wall=True):
    rng = np.random.default_rng(seed)
    weights = rng.uniform(-10, 40, grid.shape).astype(np.float32)
    passable = np.ones(grid.shape, bool)
    if wall:
        passable[15, 4:] = False
        weights[22:25, 2:6] = -np.inf
    return weights, passable


@pytest.mark.parametrize("seed, target", [(3, (6.3, -1.1)), (4, (5.0, 1.5)), (5, (2.4, -0.3))])
def test_soft_approaches_hard_as_tau_to_zero(seed, target):
    weights, passable = _scene(seed)
    start, target = np.array([0.0, 0.0]), np.array(target)
    ti, tj, _ = GRID.cell_of(jnp.asarray(target))
    weights[int(ti), int(tj)] = np.inf
    hard = sp.shortest_path_predict(weights, passable, start, target, GRID, 12)
    assert bool(hard.reached)
    errs = []
    for tau in (1e-2, 1e-4):
        soft = so.soft_path_predict(weights, passable, start, target, GRID, 12, 1.0, tau)
        errs.append(np.abs(np.asarray(soft.traj) - np.asarray(hard.traj)).max())
        assert float(soft.arrived) == pytest.approx(1.0, abs=1e-5)
    assert errs[1] < 1e-4, errs
    assert errs[0] > 10 * errs[1], "tau = 1e-2 should still be visibly soft"
    np.testing.assert_array_equal(np.asarray(soft.traj[-1]), target.astype(np.float32))


def test_soft_distance_bounds_and_limit():
    """hard <= soft <= hard + n_iter * tau * log 8, and soft -> hard as tau -> 0."""
    weights, passable = _scene(7)
    cost = sp.cell_cost(jnp.asarray(weights), jnp.asarray(passable), jnp.asarray(1.0))
    soft_cost = sp.cell_cost(jnp.asarray(weights), jnp.asarray(passable), jnp.asarray(1.0),
                             blocked=so.BLOCKED_COST)
    target = jnp.array([30, 12])
    hard, iters = sp.distance_to_target(cost, target)
    n_iter = so.default_steps(GRID)
    assert int(iters) <= n_iter
    hard = np.asarray(hard)
    fin = np.isfinite(hard)
    gaps = []
    for tau in (1e-1, 1e-2, 1e-4):
        v = np.asarray(so.soft_distance_to_target(soft_cost, target, tau, n_iter=n_iter))
        assert np.isfinite(v).all()
        assert np.all(v[fin] >= hard[fin] - 1e-4 * (1 + hard[fin]))
        assert np.all(v[fin] <= hard[fin] + n_iter * tau * np.log(8) + 1e-4 * (1 + hard[fin]))
        # Cut-off cells are reached only through an obstacle, at its finite stand-in cost.
        assert np.all(v[~fin] >= GRID.cell * so.BLOCKED_COST)
        gaps.append(np.max(v[fin] - hard[fin]))
    assert gaps[0] > gaps[1] > gaps[2] and gaps[2] < 1e-3 * n_iter


def _tiny_case():
    rng = np.random.default_rng(11)
    weights = rng.uniform(-10, 40, TINY.shape)
    weights[2, 1] = -np.inf  # obstacle
    weights[4, 3] = np.inf  # destination cell
    passable = np.ones(TINY.shape, bool)
    passable[1, 3] = False
    return weights, passable, np.array([0.02, -0.05]), np.array([0.93, 0.27])


def test_gradients_finite_and_match_finite_differences():
    with jax.enable_x64(True):
        weights, passable, start, target = _tiny_case()
        r = jnp.asarray(np.random.default_rng(0).normal(size=(6, 2)))

        def loss(w, scale, tau):
            out = so.soft_path_predict(w, passable, start, target, TINY, 6, scale, tau,
                                       n_iter=20, n_steps=20)
            return jnp.sum(out.traj * r) + 0.1 * out.value

        w0 = jnp.asarray(weights)
        gw, gs, gt = jax.grad(loss, argnums=(0, 1, 2))(w0, 1.0, 0.05)
        assert np.isfinite(np.asarray(gw)).all() and np.isfinite(gs) and np.isfinite(gt)
        finite = np.isfinite(weights)
        assert np.all(np.asarray(gw)[~finite] == 0)
        assert np.abs(np.asarray(gw)[finite]).max() > 1e-4  # the weights matter
        eps = 1e-5
        v = np.random.default_rng(1).normal(size=weights.shape) * finite
        fd = (loss(w0 + eps * v, 1.0, 0.05) - loss(w0 - eps * v, 1.0, 0.05)) / (2 * eps)
        np.testing.assert_allclose(np.sum(np.asarray(gw) * v), fd, rtol=1e-4, atol=1e-8)
        fd_s = (loss(w0, 1.0 + eps, 0.05) - loss(w0, 1.0 - eps, 0.05)) / (2 * eps)
        np.testing.assert_allclose(gs, fd_s, rtol=1e-4, atol=1e-8)
        fd_t = (loss(w0, 1.0, 0.05 + eps) - loss(w0, 1.0, 0.05 - eps)) / (2 * eps)
        np.testing.assert_allclose(gt, fd_t, rtol=1e-4, atol=1e-8)


def test_no_nan_unreachable_and_impassable_start():
    weights, passable = _scene(8)
    weights[15, :] = -np.inf  # seal the wall: the far side is unreachable
    start, target = np.array([0.0, 0.0]), np.array([6.0, 0.5])
    ti, tj, _ = GRID.cell_of(jnp.asarray(target))
    weights[int(ti), int(tj)] = np.inf
    blocked_start = weights.copy()
    blocked_start[0, 9] = -np.inf

    def loss(w):
        out = so.soft_path_predict(w, passable, start, target, GRID, 8, 1.0, 0.01)
        return jnp.sum(out.traj), out

    with jax.debug_nans(True):
        for w in (weights, blocked_start):
            (val, out), g = jax.value_and_grad(loss, has_aux=True)(jnp.asarray(w))
            assert np.isfinite(np.asarray(out.traj)).all() and np.isfinite(float(val))
            assert np.isfinite(np.asarray(g)).all()
            # Finite stand-ins: the soft walk crosses the obstacle, and its value says so.
            assert float(out.value) >= GRID.cell * so.BLOCKED_COST


def test_batch_matches_single():
    b = 3
    ws, ps = zip(*(_scene(20 + k) for k in range(b)))
    ws, ps = np.stack(ws), np.stack(ps)
    ps[1, 5:10, 3:12] = False  # a different obstacle mask per element
    ps[2, 15, :] = True
    start = np.zeros((b, 2), np.float32)
    target = np.array([[6.0, 1.0], [4.0, -1.2], [3.1, 0.2]], np.float32)
    out = so.batched_soft_path(ws, ps, start, target, GRID, 8, 1.0, 0.01)
    assert out.traj.shape == (b, 8, 2)
    for k in range(b):
        one = so.soft_path_predict(ws[k], ps[k], start[k], target[k], GRID, 8, 1.0, 0.01)
        np.testing.assert_allclose(np.asarray(out.traj[k]), np.asarray(one.traj), atol=1e-5)
        np.testing.assert_allclose(float(out.value[k]), float(one.value), rtol=1e-5)
    assert np.abs(np.asarray(out.traj[0] - out.traj[1])).max() > 0.1
