"""The motion kernels (motion/) and pfmap_plus's model (motion_model): the speed model and the
group blend against NumPy written from the formulas, the walk by hand, the scaled map (bit
for bit at scale 1, far obstacles reach it), a flat map walking exactly the speed model,
batch independence, and the edge cases under debug_nans."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pfmap_jax.models import plus as mm
from pfmap_jax.data.windows import WindowConfig, scene_batch
from pfmap_jax.errors import DataError
from pfmap_jax.maps.feature_map import build_map
from pfmap_jax.maps.personality import personalities, personality
from pfmap_jax.maps.query import scaled_map
from pfmap_jax.motion import blended_velocity, group_weights, kinematic_profile, walk_at_profile
from pfmap_jax.params import ALL_TERMS
from pfmap_jax.types import query_arrays

P12 = 12
PARAMS = mm.motion_params(decel=0.01, kappa=1.5, social_w=1.0, social_sx=1.5, social_sv=0.3)


def _profile_np(obs, v, decel, kappa, p, m=7):
    """u_j = |v| r^kappa max(1 - decel j, 0), r = chord / path of the last m steps."""
    seg = obs[-m - 1:]
    path = np.linalg.norm(np.diff(seg, axis=0), axis=1).sum()
    r = min(np.linalg.norm(seg[-1] - seg[0]) / path, 1.0) if path > 1e-6 else 1.0
    sp = np.linalg.norm(v)
    u = sp * r**kappa * np.maximum(1 - decel * np.arange(1, p + 1), 0)
    head = v / sp if sp > 1e-9 else np.array([1.0, 0.0])
    return np.cumsum(u), head


def test_speed_model_matches_the_formula():
    rng = np.random.default_rng(0)
    for _ in range(20):
        obs = np.cumsum(rng.normal(0.3, 0.2, (8, 2)), axis=0).astype(np.float32)
        v = obs[-1] - obs[-2]
        decel, kappa = rng.uniform(0, 0.05), rng.uniform(0, 3)
        s, head = kinematic_profile(jnp.asarray(obs), jnp.asarray(v), decel, kappa, p=P12)
        ws, wh = _profile_np(obs.astype(np.float64), v.astype(np.float64), decel, kappa, P12)
        np.testing.assert_allclose(np.asarray(s), ws, rtol=2e-5, atol=1e-6)
        np.testing.assert_allclose(np.asarray(head), wh, rtol=1e-5, atol=1e-6)
    still = jnp.zeros((8, 2))
    s, head = kinematic_profile(still, jnp.zeros(2), 0.01, 1.0, p=P12)
    assert np.all(np.asarray(s) == 0) and np.asarray(head).tolist() == [1.0, 0.0]


def test_group_blend_matches_the_formula():
    rng = np.random.default_rng(1)
    obs = np.cumsum(rng.normal(0.4, 0.05, (8, 2)), axis=0).astype(np.float32)
    nbr = (obs[None] + rng.normal(0, 1.5, (6, 1, 2)) + rng.normal(0, 0.05, (6, 8, 2))).astype(np.float32)
    mask = np.ones((6, 8), bool)
    mask[2, -1] = False  # not seen at the last step: no weight
    w, sx, sv = 1.0, 1.5, 0.3
    va = obs[-1] - obs[-2]
    want = []
    for k in range(6):
        if not (mask[k, -1] and mask[k, -2]):
            want.append(0.0)
            continue
        vn = nbr[k, -1] - nbr[k, -2]
        dx = np.linalg.norm(nbr[k, -1] - obs[-1])
        dv = np.linalg.norm(vn - va) / max(np.linalg.norm(va), 0.05)
        want.append(w * np.exp(-dx**2 / (2 * sx**2)) * np.exp(-dv**2 / (2 * sv**2)))
    got = np.asarray(group_weights(jnp.asarray(obs), jnp.asarray(nbr), jnp.asarray(mask), w, sx, sv))
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-7)
    vel = sum(g * (nbr[k, -1] - nbr[k, -2]) for k, g in enumerate(want)) + va
    np.testing.assert_allclose(np.asarray(blended_velocity(jnp.asarray(obs), jnp.asarray(nbr), jnp.asarray(mask),
                                                           w, sx, sv)), vel / (1 + sum(want)), rtol=1e-5)


def test_walk_at_profile_by_hand():
    verts = jnp.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [1.0, 1.0]])  # padded by repetition
    s = jnp.array([0.5, 1.5, 2.0, 3.0])
    head = jnp.array([1.0, 0.0])
    stop = np.asarray(walk_at_profile(verts, s, head, "stop"))
    np.testing.assert_allclose(stop, [[0.5, 0], [1, 0.5], [1, 1], [1, 1]], atol=1e-6)
    path = np.asarray(walk_at_profile(verts, s, head, "path"))
    np.testing.assert_allclose(path[-1], [1, 2], atol=1e-6)
    kin = np.asarray(walk_at_profile(verts, s, head, "kinematic"))
    np.testing.assert_allclose(kin[-1], [2, 1], atol=1e-6)
    point = jnp.zeros((4, 2))
    np.testing.assert_allclose(np.asarray(walk_at_profile(point, s, head, "path"))[:, 0], s, atol=1e-6)
    assert np.all(np.asarray(walk_at_profile(point, s, head, "stop")) == 0)


@pytest.fixture(scope="module")
def val_batch():
    """hotel's validation split (holds biwi_eth, with obstacles), every 40th sample."""
    b = scene_batch("hotel", "val", WindowConfig(pred_len=P12))
    return b.take(np.arange(0, b.size, 40))


def test_scaled_map_at_scale_one_is_build_map(val_batch):
    q = query_arrays(val_batch)
    cfg = mm.motion_map_config(P12, region="all")
    rng = np.random.default_rng(2)
    cand = jnp.asarray(rng.normal(0, 2, (val_batch.size, 3, P12, 2)), jnp.float32)
    cmask = jnp.asarray(rng.random((val_batch.size, 3)) > 0.3)
    dest = jnp.asarray(val_batch.fut[:, -1], jnp.float32)
    params = PARAMS.map._replace(cand_w=PARAMS.map.cand_w + 5.0, eta=jnp.asarray(-10.0))

    def both(qq, c, m, d):
        person = tuple(personalities(qq.hist, qq.hist_mask, qq.hist_nn, f=qq.obs.shape[1]))
        args = (qq.obs, qq.nbr, qq.nbr_mask, person, qq.seg, qq.seg_mask, qq.circ, qq.circ_mask, c, m, d)
        return build_map(params, cfg, *args, scale=jnp.ones(d.shape[0])), build_map(params, cfg, *args)

    got, want = jax.jit(both)(q, cand, cmask, dest)
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert (~np.asarray(want.passable)).any()  # the obstacles were in play


def test_scaled_map_reaches_far_obstacles_and_keeps_the_influence(val_batch):
    one = val_batch.take([0])
    q = jax.tree.map(lambda a: a[0], query_arrays(one))
    circ = jnp.zeros_like(q.circ).at[0].set(jnp.array([10.0, 0.0, 0.5]))
    q = q._replace(circ=circ, circ_mask=jnp.zeros_like(q.circ_mask).at[0].set(True),
                   seg_mask=jnp.zeros_like(q.seg_mask))
    cfg = mm.motion_map_config(P12, region="all")
    person = personality(q.hist, q.hist_mask, q.hist_nn, f=8)
    cand, cm = jnp.zeros((1, P12, 2)), jnp.zeros(1, bool)
    at = jax.jit(lambda k: scaled_map(PARAMS.map, cfg, q, person, cand, cm, jnp.array([5.0, 0.0]), k))
    f1, f2 = at(jnp.asarray(1.0)), at(jnp.asarray(2.0))
    assert np.asarray(f1.passable).all()  # 10 m ahead: beyond the unscaled 6.9 m grid
    blocked = np.argwhere(~np.asarray(f2.passable))
    assert len(blocked) and np.all(np.abs(blocked[:, 0] - 25) <= 2)  # row of x = 10 m at 0.4 m cells
    g = mm.MOTION_GRID
    seen = q.nbr_mask & jnp.all(jnp.abs(q.nbr / 2.0 - jnp.array([g.x_min + 3.5, 0.0])) < jnp.array([3.4, 1.8]), -1)
    inside1 = q.nbr_mask & jnp.all(jnp.abs(q.nbr - jnp.array([g.x_min + 3.5, 0.0])) < jnp.array([3.4, 1.8]), -1)
    if bool(jnp.all(seen == inside1)):  # every neighbour step inside both grids: same total influence
        np.testing.assert_allclose(float(f2.terms.neighbours.sum()), float(f1.terms.neighbours.sum()), rtol=1e-5)


def test_flat_map_walks_exactly_the_speed_model(val_batch):
    b = val_batch.take(np.arange(16))
    b = b._replace(seg_mask=np.zeros_like(b.seg_mask), circ_mask=np.zeros_like(b.circ_mask))
    cfg = mm.MotionConfig(map=mm.motion_map_config(P12, terms={"destination"}), goal="pinned", chunk=16)
    got = mm.MotionModel(PARAMS, cfg).forecast_local(b)
    want = mm.kinematic_local(PARAMS, cfg, b)
    np.testing.assert_allclose(got.traj, want, atol=2e-5)
    assert got.diagnostics.blocked_start == 0
    # the goal bowl instead: the walk ends within a cell of D (where stopping beats the last step)
    region = mm.MotionModel(PARAMS, mm.MotionConfig(map=cfg.map, chunk=16)).forecast_local(b)
    reach = 0.2 * np.sqrt(2) * np.maximum(1.0, np.linalg.norm(want[:, -1], axis=-1) / 6.0)
    assert np.all(np.linalg.norm(region.traj[:, -1] - want[:, -1], axis=-1) <= reach + 1e-4)


CFG16 = mm.MotionConfig(map=mm.motion_map_config(P12), chunk=16)


def test_rows_are_independent_of_the_batch(val_batch):
    model = mm.MotionModel(PARAMS, CFG16)
    full = model.forecast_local(val_batch.take(np.arange(32))).traj  # two chunks of 16
    part = model.forecast_local(val_batch.take(np.arange(9, 25))).traj  # one, other neighbours
    np.testing.assert_array_equal(part, full[9:25])
    # a batch smaller than the chunk is padded, not compiled at its own shape (whose fusions
    # round otherwise): the same function, the same rows
    compiled = mm.predict_chunk._cache_size()
    few = model.forecast_local(val_batch.take(np.arange(3, 8))).traj
    assert mm.predict_chunk._cache_size() == compiled
    np.testing.assert_array_equal(few, full[3:8])


def _lone(vx=0.4):
    """One agent walking +x (agent frame), no neighbours, no obstacles."""
    b = scene_batch("hotel", "val", WindowConfig(pred_len=P12)).take([0])
    obs = np.zeros_like(b.obs)
    obs[0, :, 0] = vx * np.arange(-7, 1)
    return b._replace(obs=obs, nbr_mask=np.zeros_like(b.nbr_mask), seg_mask=np.zeros_like(b.seg_mask),
                      circ_mask=np.zeros_like(b.circ_mask), hist=np.zeros_like(b.hist),
                      hist_mask=np.zeros_like(b.hist_mask), obs_steps=np.array([8]))


def test_edge_cases_never_nan(val_batch):
    wall = _lone()
    seg = np.zeros_like(wall.seg)
    seg[0, 0] = [2.0, -5.0, 2.0, 5.0]  # a wall across the way, 2 m ahead
    wall = wall._replace(seg=seg, seg_mask=np.zeros_like(wall.seg_mask) | (np.arange(seg.shape[1]) == 0))
    blocked = wall._replace(seg=np.array([[[0.0, -1.0, 0.0, 1.0]] * seg.shape[1]], np.float32))
    cases = [_lone(0.0), _lone(), wall, blocked]  # standing, alone, goal behind a wall, blocked start
    from pfmap_jax.data.windows import concat

    b = concat(cases + [val_batch.take(np.arange(12))])
    with jax.debug_nans(True):
        pred = mm.predict_chunk(PARAMS, CFG16, *mm.MotionModel(PARAMS, CFG16)._inputs(b))
        f = mm.MotionModel(PARAMS, CFG16).forecast_local(b)
    assert np.isfinite(f.traj).all() and f.diagnostics.nonfinite_fallback == 0
    assert np.all(f.traj[0] == 0.0)  # standing
    assert bool(pred.reached[1]) and not bool(pred.reached[2]) and f.traj[2, :, 0].max() < 2.0
    assert not bool(pred.started[3]) and bool(pred.started[:3].all())
    np.testing.assert_allclose(f.traj[3], mm.kinematic_local(PARAMS, CFG16, b)[3], atol=1e-6)
    assert f.diagnostics.blocked_start == int((~np.asarray(pred.started)).sum()) >= 1


def test_config_is_checked():
    for bad in (dict(goal="soft"), dict(extend="bounce"), dict(smoothing="spline"), dict(n_path=0),
                dict(scale_margin=-1.0)):
        with pytest.raises(DataError):
            mm.MotionConfig(**bad)
    assert mm.MotionConfig().map.terms == ALL_TERMS and mm.MotionConfig().map.neighbour_region == "centred"
