"""fast_map against the package's map, bit for bit (np.array_equal).

Run: ``PYTHONPATH=<worktree> pytest -q proto/test_fast_map.py`` (first run builds the
five scenes' databases into proto/.cache, about a minute). The reference is the old
kernel as the predictor runs it: ``jax.vmap(model.query_map)`` jitted, in chunks of the
shipped ``ModelConfig.chunk`` (1024, the last chunk padded as ``threads.map_chunks`` pads).
"""
from __future__ import annotations

import dataclasses
import functools
import os
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))

import data  # noqa: E402
import fast_map as FM  # noqa: E402
from pfmap_jax import feature_map  # noqa: E402
from pfmap_jax.model import query_map  # noqa: E402
from pfmap_jax.personality import personality  # noqa: E402
from pfmap_jax.threads import map_chunks  # noqa: E402

SCENES = data.SCENES


@functools.partial(jax.jit, static_argnames=("mcfg",))
def _old(params, mcfg, q, cand, cand_mask):
    return jax.vmap(lambda qq, c, m: query_map(params, mcfg, qq, c, m))(q, cand, cand_mask)


def _both(d, mcfg=None, params=None, chunk=1024):
    params = jax.tree.map(jnp.asarray, d["params"]) if params is None else params
    mcfg = d["cfg"].map if mcfg is None else mcfg
    tree = (d["q"], d["cand"], d["cand_mask"])
    old = map_chunks(lambda a: _old(params, mcfg, *a), tree, chunk, 1)
    new = map_chunks(lambda a: FM.fast_query_maps_jit(params, mcfg, *a), tree, chunk, 1)
    return old, new


def _assert_same(old, new):
    lo = jax.tree_util.tree_leaves_with_path(old)
    ln = jax.tree.leaves(new)
    assert len(lo) == len(ln)
    for (path, a), b in zip(lo, ln):
        a, b = np.asarray(a), np.asarray(b)
        assert a.shape == b.shape and a.dtype == b.dtype, jax.tree_util.keystr(path)
        if not np.array_equal(a, b):
            rows = int((a != b).reshape(a.shape[0], -1).any(axis=1).sum())
            raise AssertionError(f"{jax.tree_util.keystr(path)} differs in {rows} of {a.shape[0]} queries")


@pytest.mark.parametrize("method", data.METHODS)
@pytest.mark.parametrize("scene", SCENES)
def test_maps_bit_identical_on_every_test_query(scene, method):
    """dest and every FeatureMap field (weights, passable, target, the five terms)."""
    old, new = _both(data.load(scene, method))
    _assert_same(old, new)


# Other configurations (every switch of MapConfig), on the scenes with obstacles.
VARIANTS = [
    dict(obstacle_rule="centre"),
    dict(obstacle_margin=0.1),
    dict(linearity_rule="cone"),
    dict(dmin_reference="agent"),
    dict(dcs_rule="recent", dcs_steps=1),
    dict(normalise_destination=False),
    dict(n_candidates=1),
    dict(horizon=12, terms=feature_map.MapConfig().without("personality").terms),
    dict(terms=feature_map.MapConfig().without("destination", "candidates").terms),
    dict(terms=feature_map.MapConfig().without("neighbours", "obstacles").terms),
]


@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: ",".join(f"{k}" for k in v))
@pytest.mark.parametrize("scene", ["eth", "hotel"])
def test_maps_bit_identical_other_configs(scene, variant):
    d = data.load(scene, "pfmap")
    mcfg = dataclasses.replace(d["cfg"].map, **variant)
    old, new = _both(d, mcfg)
    _assert_same(old, new)


def test_tuned_like_params_bit_identical():
    """Arbitrary (non-round) weights: the sums of phi_in / phi_c are order-sensitive."""
    d = data.load("zara2", "pfmap")
    rng = np.random.default_rng(0)
    params = jax.tree.map(lambda a: jnp.asarray(np.asarray(a) * rng.uniform(0.7, 1.3, np.shape(a)), a.dtype),
                          d["params"])
    old, new = _both(d, params=params)
    _assert_same(old, new)


def test_chunk_sizes_bit_identical():
    d = data.tile(data.load("hotel", "pfmap"), 1500)
    for chunk in (256, 4096):
        old, new = _both(d, chunk=chunk)
        _assert_same(old, new)


# ----------------------------------------------------------------------------- helpers


def _threshold_inputs():
    dense = np.arange(np.float32(0.125).view(np.int32), np.float32(16.0).view(np.int32), 7,
                      dtype=np.int32).view(np.float32)  # 1/7 of every float32 in [1/8, 16)
    rng = np.random.default_rng(1)
    wide = (10.0 ** rng.uniform(-30, 30, 200_000)).astype(np.float32)
    edge = np.array([0.0, -0.0, 1e-45, 1e-38, 1e-19, 3.4e38, np.inf, -1.0, -1e-30, 0.2, 0.5, 1.0], np.float32)
    return np.concatenate([dense, wide, edge])


def test_sqrt_threshold_is_the_largest_passing_float():
    """T(d) = max{x : sqrt(x) <= d} against NumPy's IEEE sqrt, where d^2 is a normal float
    (XLA:CPU flushes denormals to zero, NumPy does not: below, see the next test)."""
    d = _threshold_inputs()
    t = np.asarray(jax.jit(FM.sqrt_threshold)(jnp.asarray(d)))
    assert np.all(t[d < 0] == -1.0)
    sel = (d >= 0) & (d > 2.0 ** -60)
    dp, tp = d[sel], t[sel]
    with np.errstate(over="ignore", invalid="ignore"):
        assert np.all(np.sqrt(tp) <= dp)
        nxt = np.nextafter(tp, np.float32(np.inf))
        assert np.all((np.sqrt(nxt) > dp) | (tp == np.inf))
    assert float(FM.sqrt_threshold(jnp.float32(np.nan))) == -1.0  # no x passes, as sqrt(x) <= nan


def test_sqrt_threshold_equivalence_inside_xla():
    """``sqrt(x) <= d  ==  x <= T(d)`` as XLA evaluates both (denormals flushed), for x a
    few ulps either side of T(d) and x = 0, for every d of the previous test."""
    d = jnp.asarray(_threshold_inputs())

    @jax.jit
    def check(d):
        t = FM.sqrt_threshold(d)
        tb = jax.lax.bitcast_convert_type(jnp.maximum(t, 0.0), jnp.int32)
        ok = jnp.ones(d.shape, bool)
        for k in range(-3, 4):
            x = jax.lax.bitcast_convert_type(jnp.maximum(tb + k, 0), jnp.float32)
            ok &= (jnp.sqrt(x) <= d) == (x <= t)
        return ok & ((jnp.sqrt(jnp.float32(0)) <= d) == (0 <= t))

    assert bool(jnp.all(check(d)))


def test_pack_history_matches_argsort():
    rng = np.random.default_rng(2)
    hist = rng.standard_normal((512, 64, 2)).astype(np.float32)
    mask = rng.random((512, 64)) < rng.random((512, 1))
    mask[0] = False
    mask[1] = True
    pts, msk = jax.jit(FM.pack_history)(jnp.asarray(hist), jnp.asarray(mask))
    order = np.argsort(mask.astype(np.int32), axis=1, kind="stable")
    ref_pts = np.take_along_axis(hist, order[..., None], axis=1)
    ref_msk = np.take_along_axis(mask, order, axis=1)
    assert np.array_equal(np.asarray(msk), ref_msk)
    assert np.array_equal(np.asarray(pts), ref_pts)  # a permutation: every slot, valid or not


def test_personality_features_match():
    d = data.load("univ", "pfmap")
    q = {k: jnp.asarray(v[:4096]) for k, v in d["q"].items()}
    ref = jax.jit(jax.vmap(lambda h, m, n: personality(h, m, n, f=8)))(q["hist"], q["hist_mask"], q["hist_nn"])
    got = jax.jit(lambda h, m, n: FM.fast_personalities(feature_map.MapConfig(), h, m, n, f=8))(
        q["hist"], q["hist_mask"], q["hist_nn"])
    for a, b in zip(ref, got):
        assert np.array_equal(np.asarray(a), np.asarray(b))


def test_scatter_cells_matches_scatter():
    g = feature_map.MapConfig().grid
    rng = np.random.default_rng(3)
    xy = rng.uniform([-1, -2.5], [8, 2.5], (300, 96, 2)).astype(np.float32)
    xy[:, :10] = xy[:, :1]  # repeated cells: the order of the additions matters
    vals = (rng.standard_normal((300, 96)) * 10.0 ** rng.uniform(-8, 1, (300, 96))).astype(np.float32)
    cfg = feature_map.MapConfig()
    ref = jax.jit(jax.vmap(lambda p, v: feature_map._scatter(cfg, p, v)))(xy, vals)
    got = jax.jit(lambda p, v: FM.scatter_cells(g, p, v))(xy, vals)
    assert np.array_equal(np.asarray(ref), np.asarray(got))
