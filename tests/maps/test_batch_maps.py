"""The batch layout of the map stage (``maps.batch``, ``maps.batch_terms``) against the
per-agent definition (``maps.query.query_map`` vmapped), bit for bit (``np.array_equal``) on
every field: dest, the personality and every FeatureMap field (weights, passable, target,
the five terms). Default: hotel's test queries (it has segments and circles) with synthetic
candidates, plus the kernels' own properties; ``-m slow``: every test query of the five
scenes with the shipped models' matched candidates, and every ``MapConfig`` switch.
"""
from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import stage_queries as SQ
from pfmap_jax.maps import batch_terms as BT
from pfmap_jax.maps.batch import batch_personality, batch_query_maps, pack_history
from pfmap_jax.maps.feature_map import _scatter
from pfmap_jax.maps.personality import personalities
from pfmap_jax.maps.query import query_map
from pfmap_jax.params import MapConfig
from pfmap_jax.threads import map_chunks


@functools.partial(jax.jit, static_argnames=("mcfg",))
def _per_agent(params, mcfg, q, cand, cand_mask):
    return jax.vmap(lambda qq, c, m: query_map(params, mcfg, qq, c, m))(q, cand, cand_mask)


def _both(params, mcfg, q, cand, cand_mask, chunk=1024):
    """(old, new) as the predictor runs them: chunks of ``chunk``, the last one padded."""
    params = jax.tree.map(jnp.asarray, params)
    tree = (q, cand, cand_mask)
    old = map_chunks(lambda a: tuple(_per_agent(params, mcfg, *a)), tree, chunk, 1)
    new = map_chunks(lambda a: tuple(batch_query_maps(params, mcfg, *a)), tree, chunk, 1)
    return old, new


def assert_same(old, new):
    lo = jax.tree_util.tree_leaves_with_path(old)
    ln = jax.tree.leaves(new)
    assert len(lo) == len(ln)
    for (path, a), b in zip(lo, ln):
        a, b = np.asarray(a), np.asarray(b)
        name = jax.tree_util.keystr(path)
        assert a.shape == b.shape and a.dtype == b.dtype, name
        if not np.array_equal(a, b):
            rows = int((a != b).reshape(a.shape[0], -1).any(axis=1).sum())
            raise AssertionError(f"{name} differs in {rows} of {a.shape[0]} queries")


@pytest.fixture(scope="module")
def hotel():
    return SQ.synthetic("hotel", "pfmap", n=512)


def test_maps_bit_identical_hotel(hotel):
    params, cfg, q, cand, mask = hotel
    assert q.seg_mask.any() and q.circ_mask.any() and not mask.all()  # the cases are exercised
    old, new = _both(params, cfg.map, q, cand, mask, chunk=512)
    assert_same(old, new)
    fmap = old[0]
    assert np.asarray(fmap.terms.min_distance).any() and np.asarray(fmap.terms.speed).any()
    assert not np.asarray(fmap.passable).all() and not np.asarray(fmap.target_inside).all()


def test_tuned_like_params_and_padded_chunk(hotel):
    """Non-round weights (the sums of phi_in and phi_c are order-sensitive) and a batch that
    does not fill its chunk (padding rows)."""
    params, cfg, q, cand, mask = hotel
    rng = np.random.default_rng(0)
    params = jax.tree.map(lambda a: np.asarray(a) * rng.uniform(0.7, 1.3, np.shape(a)).astype(np.asarray(a).dtype),
                          params)
    sub = jax.tree.map(lambda a: a[:300], (q, cand, mask))
    old, new = _both(params, cfg.map, *sub, chunk=512)
    assert_same(old, new)


def _threshold_inputs():
    dense = np.arange(np.float32(0.125).view(np.int32), np.float32(16.0).view(np.int32), 7,
                      dtype=np.int32).view(np.float32)  # every 7th float32 in [1/8, 16)
    rng = np.random.default_rng(1)
    wide = (10.0 ** rng.uniform(-30, 30, 200_000)).astype(np.float32)
    edge = np.array([0.0, -0.0, 1e-45, 1e-38, 1e-19, 3.4e38, np.inf, -1.0, -1e-30, 0.2, 0.5, 1.0], np.float32)
    return np.concatenate([dense, wide, edge])


def test_sqrt_threshold_is_the_largest_passing_float():
    """T(d) = max{x : sqrt(x) <= d} against NumPy's IEEE sqrt, where d^2 is a normal float
    (XLA:CPU flushes denormals to zero, NumPy does not: see the next test)."""
    d = _threshold_inputs()
    t = np.asarray(jax.jit(BT.sqrt_threshold)(jnp.asarray(d)))
    assert np.all(t[d < 0] == -1.0)
    sel = (d >= 0) & (d > 2.0 ** -60)
    dp, tp = d[sel], t[sel]
    with np.errstate(over="ignore", invalid="ignore"):
        assert np.all(np.sqrt(tp) <= dp)
        nxt = np.nextafter(tp, np.float32(np.inf))
        assert np.all((np.sqrt(nxt) > dp) | (tp == np.inf))
    assert float(BT.sqrt_threshold(jnp.float32(np.nan))) == -1.0  # no x passes, as sqrt(x) <= nan


def test_sqrt_threshold_equivalence_inside_xla():
    """``sqrt(x) <= d  ==  x <= T(d)`` as XLA evaluates both (denormals flushed), for x a few
    ulps either side of T(d) and x = 0, for every d of the previous test."""
    d = jnp.asarray(_threshold_inputs())

    @jax.jit
    def check(d):
        t = BT.sqrt_threshold(d)
        tb = jax.lax.bitcast_convert_type(jnp.maximum(t, 0.0), jnp.int32)
        ok = jnp.ones(d.shape, bool)
        for k in range(-3, 4):
            x = jax.lax.bitcast_convert_type(jnp.maximum(tb + k, 0), jnp.float32)
            ok &= (jnp.sqrt(x) <= d) == (x <= t)
        return ok & ((jnp.sqrt(jnp.float32(0)) <= d) == (0 <= t))

    assert bool(jnp.all(check(d)))


def test_pack_history_matches_stable_argsort():
    rng = np.random.default_rng(2)
    hist = rng.standard_normal((512, 64, 2)).astype(np.float32)
    mask = rng.random((512, 64)) < rng.random((512, 1))
    mask[0] = False
    mask[1] = True
    pts, msk = jax.jit(pack_history)(jnp.asarray(hist), jnp.asarray(mask))
    order = np.argsort(mask.astype(np.int32), axis=1, kind="stable")
    assert np.array_equal(np.asarray(msk), np.take_along_axis(mask, order, axis=1))
    assert np.array_equal(np.asarray(pts), np.take_along_axis(hist, order[..., None], axis=1))  # every slot


def test_personality_matches_with_gaps_and_empty_histories():
    """Random masks (gaps, empty, full, one point) and stationary agents, under debug_nans."""
    rng = np.random.default_rng(6)
    B, L = 128, 64
    hist = np.cumsum(rng.normal(0, 0.3, (B, L, 2)), axis=1).astype(np.float32)
    hist[:16] = hist[:16, :1]  # stationary
    mask = rng.random((B, L)) < rng.random((B, 1))
    mask[16], mask[17], mask[18] = False, True, np.arange(L) == 5
    nn = np.where(rng.random((B, L)) < 0.2, np.inf, rng.uniform(0.2, 5, (B, L))).astype(np.float32)
    with jax.debug_nans(True):
        ref = jax.jit(lambda h, m, n: personalities(h, m, n, f=8))(hist, mask, nn)
        got = jax.jit(lambda h, m, n: batch_personality(h, m, n, f=8))(hist, mask, nn)
    assert_same(tuple(ref), tuple(got))
    assert (np.asarray(got.l) == -1).any()  # the stationary rule is exercised


def test_scatter_cells_matches_vmapped_scatter():
    cfg = MapConfig()
    rng = np.random.default_rng(3)
    xy = rng.uniform([-1, -2.5], [8, 2.5], (300, 96, 2)).astype(np.float32)
    xy[:, :10] = xy[:, :1]  # repeated cells: the order of the additions matters
    vals = (rng.standard_normal((300, 96)) * 10.0 ** rng.uniform(-8, 1, (300, 96))).astype(np.float32)
    ref = jax.jit(jax.vmap(lambda p, v: _scatter(cfg, p, v)))(xy, vals)
    got = jax.jit(lambda p, v: BT.scatter_cells(cfg.grid, p, v))(xy, vals)
    assert np.array_equal(np.asarray(ref), np.asarray(got))


# ----------------------------------------------------------------------------- slow: the sweep


@pytest.mark.slow
@pytest.mark.parametrize("method", SQ.METHODS)
@pytest.mark.parametrize("scene", SQ.SCENES)
def test_maps_bit_identical_on_every_test_query(scene, method):
    params, cfg, q, cand, mask = SQ.matched(scene, method)
    old, new = _both(params, cfg.map, q, cand, mask, chunk=cfg.chunk)
    assert_same(old, new)


VARIANTS = [
    dict(obstacle_rule="centre"),
    dict(obstacle_margin=0.1),
    dict(linearity_rule="cone"),
    dict(dmin_reference="agent"),
    dict(dcs_rule="recent", dcs_steps=1),
    dict(normalise_destination=False),
    dict(n_candidates=1),
    dict(neighbour_region="centred"),
    dict(neighbour_region="ahead"),
    dict(terms=MapConfig().without("personality").terms),
    dict(terms=MapConfig().without("destination", "candidates").terms),
    dict(terms=MapConfig().without("neighbours", "obstacles").terms),
]


@pytest.mark.slow
@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: ",".join(v))
@pytest.mark.parametrize("scene", ["eth", "hotel"])
def test_maps_bit_identical_other_configs(scene, variant):
    params, cfg, q, cand, mask = SQ.synthetic(scene, "pfmap")
    mcfg = dataclasses.replace(cfg.map, **variant)
    old, new = _both(params, mcfg, q, cand, mask)
    assert_same(old, new)
