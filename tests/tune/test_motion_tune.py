"""The soft path with a stop action (path/soft.py) and pfmap_plus's optax tuning
(tune/motion.py, tune/motion_fit.py): the soft cost-to-go tends to the hard one
(path.relax.relax_from) as tau -> 0, the Boltzmann walk ends in the bowl's cell, the
reparametrisation round-trips; on real queries under today's pfmap_plus defaults: the
soft predictor stays close to the hard model, clean and with tracker noise (it must follow
the hard model's velocity rule); fit_motion returns the best checkpoint's weights, never a
checkpoint worse than the start on any validation batch under "worst"; under -m slow:
finite gradients for every tuned leaf and optax steps that lower the loss, and with a scene
memory (zara) the soft predictor close to the hard one and a gradient for each memory weight."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pfmap_jax.models import plus as mm
from pfmap_jax.grid import GridConfig
from pfmap_jax.path.soft import UNREACHED
from pfmap_jax.path.relax import relax_from
from pfmap_jax.path.soft import soft_relax_from, soft_rollout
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
    assert float(low.map.w0) == -50.0 * tm.SIGNED_UNIT  # signed


@pytest.fixture(scope="module")
def real():
    """hotel validation windows (every 200th), clean and with 0.1 m of tracker noise, and
    pfmap_plus's config for hotel with today's defaults (its velocity row)."""
    from pfmap_jax.data.windows import WindowConfig
    from pfmap_jax.harness.noise import noisy_scene_batch
    from pfmap_jax.methods import Context
    from pfmap_jax.methods.plus import plus_config, plus_options
    from pfmap_jax.types import query_arrays

    window = WindowConfig(pred_len=12)
    clean, noisy = (noisy_scene_batch("hotel", "val", window, s)[0] for s in (0.0, 0.1))
    idx = np.arange(0, clean.size, 200)
    clean, noisy = clean.take(idx), noisy.take(idx)
    ctx = Context(window=window, scene="hotel")
    cfg = plus_config(ctx, plus_options(ctx))
    assert cfg.velocity == "adaptive"
    return clean, query_arrays(clean), cfg, noisy


@pytest.mark.parametrize("noisy", [pytest.param(False, marks=pytest.mark.slow), True])
def test_soft_predictions_follow_the_hard_model(real, noisy):
    """Soft (tau 0.01) against hard pfmap_plus with today's defaults; with 0.1 m of noise the
    velocity rule dominates the gap, so a soft predictor with another rule fails here."""
    from pfmap_jax.types import query_arrays

    b, q, cfg, nb = real
    if noisy:
        b, q = nb, query_arrays(nb)
    p = mm.motion_params()
    soft = np.asarray(tm.soft_predict_chunk(p, cfg, q))
    hard = mm.MotionModel(p, cfg).forecast_local(b).traj
    gap = np.linalg.norm(soft - hard, axis=-1)
    assert np.isfinite(soft).all() and gap.mean() < 0.06 and np.median(gap[:, -1]) < 0.1, (gap.mean(),
                                                                                          np.median(gap[:, -1]))


def test_fit_returns_the_best_checkpoint_and_never_a_worse_one(real):
    """A deliberately wild fit (lr 0.5): the result is the checkpoint the history says is best
    (its hard scores recomputed), under "worst" no worse than the start on either batch."""
    from pfmap_jax.tune.motion_fit import MotionFitConfig, fit_motion, hard_scores

    b, _, cfg, nb = real
    base = mm.motion_params()
    fc = MotionFitConfig(steps=12, batch_size=8, lr=0.5, eval_every=3, patience=10, criterion="worst")
    fit = fit_motion(base, cfg, b, [b, nb], fc)
    h = {r["step"]: r for r in fit.history}
    assert [r["step"] for r in fit.history] == [0, 3, 6, 9, 12]
    assert fit.history[0]["criterion"] == 0.0
    best = h[fit.best_step]
    assert best["criterion"] == min(r["criterion"] for r in fit.history)
    got = hard_scores(fit.params, cfg, [b, nb])
    for i, (a, f) in enumerate(got):
        np.testing.assert_allclose([a, f], [best[f"val_ade_{i}"], best[f"val_fde_{i}"]], rtol=1e-6)
        assert a + f <= fit.history[0][f"val_ade_{i}"] + fit.history[0][f"val_fde_{i}"] + 1e-9
    assert len({round(r["criterion"], 6) for r in fit.history}) > 1  # the fit moved the weights


@pytest.mark.slow
def test_gradients_reach_the_tuned_leaves_and_steps_lower_the_loss(real):
    b, q, cfg, _ = real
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


@pytest.fixture(scope="module")
def zara_memory():
    """zara1's validation windows of crowds_zara02 (every 10th of the first 300) and the memory
    of crowds_zara03's training file (the leave-one-file-out rule of data.sites)."""
    from pfmap_jax.data.readers import bundled_obstacles, read_trajectories, split_files
    from pfmap_jax.data.windows import WindowConfig, windows_from_frame
    from pfmap_jax.maps.memory import build_layers
    from pfmap_jax.methods import Context
    from pfmap_jax.methods.plus import plus_config, plus_options

    window = WindowConfig(pred_len=12)
    path = next(p for p in split_files("zara1", "val") if "zara02" in p.name)
    b = windows_from_frame(read_trajectories(path), window, name="crowds_zara02",
                           obstacles=bundled_obstacles("crowds_zara02"))
    b = b.take(np.arange(0, min(300, b.size), 10))
    layers = build_layers([read_trajectories(p) for p in split_files("zara1", "train") if "zara03" in p.name], 10)
    ctx = Context(window=window, scene="zara1")
    return b, layers, plus_config(ctx, plus_options(ctx))


@pytest.mark.slow
def test_soft_memory_terms_follow_the_hard_model_and_carry_gradients(zara_memory):
    """With a memory the soft predictor stays close to the hard one (goal along the flow, lane
    costs), and every memory weight gets a gradient, also from 0 (the memory off)."""
    from pfmap_jax.maps.memory import MemoryInput, device_layers, memory_params
    from pfmap_jax.types import query_arrays

    b, layers, cfg = zara_memory
    p, q, fut = mm.motion_params(**{"social_w": 0.5}), query_arrays(b), jnp.asarray(b.fut, jnp.float32)
    origin, rot = jnp.asarray(b.origin, jnp.float32), jnp.asarray(b.rotation, jnp.float32)
    dev = device_layers(layers)
    mp = memory_params(path_w=2.0, density_w=1.0, goal_w=0.5)
    hard = mm.MotionModel(p, cfg, memory=(layers, mp)).forecast_local(b).traj
    plain = mm.MotionModel(p, cfg).forecast_local(b).traj
    assert np.abs(hard - plain).max() > 0.05  # the memory moves these windows
    soft = np.asarray(tm.soft_predict_chunk(p, cfg, q, mem=MemoryInput(dev, mp, origin, rot)))
    gap = np.linalg.norm(soft - hard, axis=-1)
    assert gap.mean() < 0.06 and np.median(gap[:, -1]) < 0.1, (gap.mean(), np.median(gap[:, -1]))
    for start in (mp, memory_params()):
        raw = tm.unconstrain(p, start)
        grads = jax.grad(tm.soft_loss)(raw, p, cfg, q, fut, tm.SOFT_TAU, tm.N_SOFT, MemoryInput(dev, start, origin, rot))
        for k in tm.MEMORY_TUNED:
            g = float(grads["memory." + k])
            assert np.isfinite(g) and abs(g) > 0, (k, g)


def test_memory_goal_has_finite_gradients_where_the_memory_holds_nothing():
    """Where no memory point agrees (an empty memory: the flow vector is 0) the goal walks
    straight, and its gradient in every input stays finite (the tuner skips a non-finite step)."""
    from pfmap_jax.maps.memory import MemoryLayers, memory_goal, memory_params

    z = np.zeros((6, 6), np.float32)
    layers = MemoryLayers(np.zeros(2, np.float32), np.float32(0.5), np.zeros((6, 6, 8), np.float32), z, z)
    s = jnp.cumsum(jnp.full(12, 0.4))

    def goal(w, u):
        return jnp.sum(memory_goal(layers, memory_params(goal_w=w), jnp.ones(2), jnp.eye(2), jnp.ones(2),
                                   jnp.array([1.0, 0.0]), s * u))

    np.testing.assert_allclose(float(goal(0.3, 1.0)), 2.0 + s[-1], rtol=1e-6)
    grads = jax.grad(goal, argnums=(0, 1))(0.3, 1.0)
    assert all(np.isfinite(float(g)) for g in grads), grads
