"""The soft path with a stop action (path/soft_goal.py) and pfmap_plus's optax tuning
(tune/motion.py): the soft cost-to-go tends to the hard one (path.terminal.relax_from) as
tau -> 0, the Boltzmann walk ends in the bowl's cell, the reparametrisation round-trips;
under -m slow, on real queries: soft close to hard, finite gradients for every tuned leaf,
and optax steps that lower the loss."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pfmap_jax.models import plus as mm
from pfmap_jax.grid import GridConfig
from pfmap_jax.path.soft import UNREACHED
from pfmap_jax.path.soft_goal import soft_relax_from, soft_rollout
from pfmap_jax.path.terminal import relax_from
from pfmap_jax.tune import motion as tm

G = GridConfig(x_min=-0.1, width=1.0)  # a small grid: rows x cols of 0.2 m


def _bowl(target, w=5.0):
    c = np.asarray(G.centres())
    return (w * np.sum((c - np.asarray(target)) ** 2, -1)).astype(np.float32)


def test_soft_cost_to_go_tends_to_the_hard_one():
    rng = np.random.default_rng(0)
    cost = rng.uniform(0.5, 2.0, (G.rows, G.cols)).astype(np.float32)
    init = _bowl([0.9, 0.1])
    hard, _ = relax_from(jnp.asarray(cost), jnp.asarray(init), cell=G.cell)
    gaps = []
    for tau in (1e-2, 1e-3, 1e-4):
        soft = soft_relax_from(jnp.asarray(cost), jnp.asarray(init), tau, cell=G.cell, n_iter=G.rows * G.cols)
        gaps.append(np.abs(np.asarray(soft) - np.asarray(hard)).max())
    assert gaps[0] > 5 * gaps[1] > 25 * gaps[2] and gaps[2] < 1e-2, gaps  # O(tau)
    assert np.all(np.asarray(soft) <= init + 1e-5)  # stopping is always an option


def test_boltzmann_walk_ends_in_the_bowl():
    cost = np.ones((G.rows, G.cols), np.float32)
    target_ij = (4, 2)
    c = np.asarray(G.centres())
    init = _bowl(c[target_ij], w=50.0)
    init[0, 0] = UNREACHED  # a cell one cannot stop in changes nothing here
    tau = 1e-3
    v = soft_relax_from(jnp.asarray(cost), jnp.asarray(init), tau, cell=G.cell, n_iter=40)
    m, stopped = soft_rollout(v, jnp.asarray(cost), jnp.asarray(init), tau, jnp.array([0, 2]), jnp.asarray(c),
                              cell=G.cell, n_steps=12)
    np.testing.assert_allclose(np.asarray(m[-1]), c[target_ij], atol=1e-3)
    np.testing.assert_allclose(np.asarray(m[0]), c[1, 2], atol=1e-3)  # one step straight ahead
    assert abs(float(stopped) - 1.0) < 1e-3


def test_reparametrisation_round_trips_and_keeps_positives_positive():
    p = mm.motion_params(decel=0.005, kappa=2.0, social_w=0.5, social_sx=1.0, social_sv=0.3, w_goal=16.0)
    back = tm.constrain(tm.unconstrain(p), p)
    for k in tm.TUNED:
        np.testing.assert_allclose(float(getattr(back, k)), float(getattr(p, k)), rtol=1e-4)
    for k in tm.MAP_TUNED:
        np.testing.assert_allclose(float(getattr(back.map, k)), float(getattr(p.map, k)), rtol=1e-4)
    low = tm.constrain({k: jnp.asarray(-50.0) for k in tm.unconstrain(p)}, p)
    assert all(float(getattr(low, k)) > 0 for k in tm.TUNED)
    assert float(low.map.w0) == -50.0  # signed


@pytest.fixture(scope="module")
def real():
    from pfmap_jax.data.windows import WindowConfig, scene_batch
    from pfmap_jax.types import query_arrays

    b = scene_batch("hotel", "val", WindowConfig(pred_len=12))
    b = b.take(np.arange(0, b.size, 400))
    cfg = mm.MotionConfig(map=mm.motion_map_config(12))
    return b, query_arrays(b), cfg


@pytest.mark.slow
def test_soft_predictions_are_close_to_the_hard_model(real):
    b, q, cfg = real
    p = mm.motion_params()
    soft = np.asarray(tm.soft_predict_chunk(p, cfg, q))
    hard = mm.MotionModel(p, cfg).forecast_local(b).traj
    gap = np.linalg.norm(soft - hard, axis=-1)
    assert np.isfinite(soft).all() and gap.mean() < 0.1 and np.median(gap[:, -1]) < 0.15, gap.mean()


@pytest.mark.slow
def test_gradients_reach_the_tuned_leaves_and_steps_lower_the_loss(real):
    b, q, cfg = real
    p = mm.motion_params(decel=0.003, kappa=0.3, social_w=0.3)
    raw = tm.unconstrain(p)
    fut = jnp.asarray(b.fut, jnp.float32)
    grads = jax.grad(tm.soft_loss)(raw, p, cfg, q, fut)
    assert all(np.isfinite(float(v)) for v in grads.values())
    assert all(abs(float(grads[k])) > 0 for k in ("decel", "kappa", "social_w", "social_sx", "social_sv"))
    opt, step = tm.make_motion_step(cfg, 0.05)
    state, first = opt.init(raw), float(tm.soft_loss(raw, p, cfg, q, fut))
    for _ in range(5):
        raw, state, loss, finite = step(raw, state, p, q, fut, jnp.asarray(tm.SOFT_TAU))
        assert bool(finite)
    assert float(tm.soft_loss(raw, p, cfg, q, fut)) < first
