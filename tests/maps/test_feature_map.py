"""Feature map (eq. 13), Imp (eqs. 1-2), destination (eq. 14) and the parameter pytree."""
import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pfmap_jax.grid import GridConfig
from pfmap_jax.maps.destination import constant_speed_point, predict_destination, predict_destinations
from pfmap_jax.maps.feature_map import MapTerms, build_map, sqrt_threshold, with_infinities
from pfmap_jax.maps.influence import central_motion, imp, neighbour_influence
from pfmap_jax.params import ALL_TERMS, K_MAX, MapConfig, MapParams, default_params
from pfmap_jax.types import first, one_batch

F, P, K, S, C, KC = 8, 8, 3, 2, 2, 3
G = GridConfig()
PARAMS = default_params()
CFG = MapConfig(horizon=P)


def centre(i, j):
    return np.array([G.x_min + (i + 0.5) * G.cell, G.y_min + (j + 0.5) * G.cell], np.float32)


def scene(**over):
    """An empty query: agent walking +x at 0.4 m/step (1 m/s), nothing else."""
    s = dict(
        obs=np.stack([np.arange(-F + 1, 1) * 0.4, np.zeros(F)], -1).astype(np.float32),
        nbr=np.zeros((K, F, 2), np.float32),
        nbr_mask=np.zeros((K, F), bool),
        person=(np.float32(-1.0), np.float32(0.0), np.float32(0.0)),
        seg=np.zeros((S, 4), np.float32),
        seg_mask=np.zeros(S, bool),
        circ=np.zeros((C, 3), np.float32),
        circ_mask=np.zeros(C, bool),
        cand=np.full((KC, P, 2), -50.0, np.float32),  # outside the grid
        cand_mask=np.zeros(KC, bool),
        dest=np.array([3.0, 0.1], np.float32),
    )
    s.update(over)
    return s


def single(params, cfg, obs, nbr, nbr_mask, person, seg, seg_mask, circ, circ_mask, cand, cand_mask, dest):
    """``build_map`` of one query: a batch of one."""
    return first(build_map(params, cfg, *one_batch((obs, nbr, nbr_mask, tuple(person), seg, seg_mask, circ,
                                                    circ_mask, cand, cand_mask, dest))))


_single = jax.jit(single, static_argnames=("cfg",))


def run(cfg=CFG, params=PARAMS, **over):
    return jax.tree.map(np.asarray, _single(params, cfg, **scene(**over)))


def ref_imp(d, front, v):
    """Eqs. 1-2 written literally."""
    if front:
        return np.exp(-0.5 * d**2 / (2 / v)) * np.exp(-0.5 * d**2 / v)
    return np.exp(-0.5 * d**2 / (2 / v)) * np.exp(-0.5 * d**2 / (1 / (2 * v)))


# ---------------------------------------------------------------- parameters and config


def test_params_are_a_float_pytree_with_the_paper_values():
    p = default_params()
    assert isinstance(p, MapParams)
    leaves = jax.tree.leaves(p)
    assert all(jnp.issubdtype(x.dtype, jnp.floating) for x in leaves)
    assert float(p.w0) == 5.0 and p.cand_w.shape == (K_MAX,) and p.dest_w.shape == (K_MAX + 1,)
    np.testing.assert_allclose(p.cand_w[:3], [30, 15, 10])
    np.testing.assert_allclose(p.dest_w[:3], [0.30, 0.15, 0.10])
    assert float(p.dest_w[-1]) == pytest.approx(0.80)
    assert (float(p.mu), float(p.nu), float(p.eta)) == (20.0, 10.0, -10.0)
    assert (float(p.nbr_scale), float(p.nbr_decay)) == (3.0, pytest.approx(0.1))


def test_config_is_hashable_and_ablations_work():
    cfg = MapConfig()
    assert hash(cfg) == hash(MapConfig()) and cfg.terms == ALL_TERMS
    assert "speed" not in cfg.without("speed").terms
    assert cfg.without("speed").terms | {"speed"} == ALL_TERMS
    assert cfg.without("personality").terms == ALL_TERMS - {"linearity", "speed", "min_distance"}
    assert MapConfig(terms={"speed"}).terms == frozenset({"speed"})
    with pytest.raises(ValueError):
        cfg.without("nonsense")
    with pytest.raises(ValueError):
        MapConfig(n_candidates=K_MAX + 1)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.horizon = 3


# ---------------------------------------------------------------- Imp


def test_imp_hand_values_front_and_behind():
    for d, v in [(1.0, 1.0), (0.7, 1.4), (2.0, 0.5)]:
        assert float(imp(d, True, v)) == pytest.approx(ref_imp(d, True, v), rel=1e-6)
        assert float(imp(d, False, v)) == pytest.approx(ref_imp(d, False, v), rel=1e-6)
    assert float(imp(1.0, True, 1.0)) == pytest.approx(np.exp(-0.75), rel=1e-6)
    assert float(imp(1.0, False, 1.0)) == pytest.approx(np.exp(-1.25), rel=1e-6)
    assert float(imp(0.0, True, 1.3)) == 1.0


def test_neighbour_influence_front_behind_and_masking():
    obs = scene()["obs"]  # 1 m/s along +x
    speed, heading = central_motion(jnp.asarray(obs))
    np.testing.assert_allclose(speed, 1.0, rtol=1e-5)
    np.testing.assert_allclose(heading, np.tile([1.0, 0.0], (F, 1)), atol=1e-6)
    nbr = np.stack([obs + [1.0, 0.0], obs + [-1.0, 0.0], obs + [0.6, -0.8]])
    mask = np.ones((3, F), bool)
    mask[2, :4] = False
    out = np.asarray(neighbour_influence(obs, nbr, mask))
    np.testing.assert_allclose(out[0], ref_imp(1.0, True, 1.0), rtol=1e-5)
    np.testing.assert_allclose(out[1], ref_imp(1.0, False, 1.0), rtol=1e-5)
    np.testing.assert_allclose(out[2, 4:], ref_imp(1.0, True, 1.0), rtol=1e-5)
    assert np.all(out[2, :4] == 0)



def test_neighbour_influence_at_one_step_is_that_column_bit_for_bit():
    rng = np.random.default_rng(3)
    obs = np.cumsum(rng.normal(0.4, 0.3, (F, 2)), axis=0).astype(np.float32)
    nbr = (obs[None] + rng.normal(0, 2.0, (5, F, 2))).astype(np.float32)
    mask = rng.random((5, F)) > 0.3
    whole = np.asarray(jax.jit(neighbour_influence)(obs, nbr, mask))
    for t in (-1, 0, 3):
        one = np.asarray(jax.jit(lambda o, n, m, t=t: neighbour_influence(o, n, m, step=t))(obs, nbr, mask))
        assert one.shape == (5,)
        np.testing.assert_array_equal(one, whole[:, t])
    assert np.any(whole[:, -1] > 0) and np.any(whole[:, -1] == 0)

def test_imp_stationary_agent_is_finite():
    obs = np.zeros((F, 2), np.float32)
    nbr = np.array([[[1.0, 0.0]] * F, [[-1.0, 0.0]] * F, [[0.0, 0.0]] * F], np.float32)
    with jax.debug_nans(True):
        out = np.asarray(jax.jit(neighbour_influence)(obs, nbr, np.ones((3, F), bool)))
        g = jax.jit(jax.grad(lambda o: neighbour_influence(o, nbr, np.ones((3, F), bool)).sum()))(obs)
    assert np.all(np.isfinite(out)) and np.all(np.isfinite(np.asarray(g)))
    # v -> 0: the front lobe vanishes, the behind lobe tends to 1, Imp(d = 0) = 1.
    np.testing.assert_allclose(out[0], 0.0, atol=1e-6)
    np.testing.assert_allclose(out[1], 1.0)
    np.testing.assert_allclose(out[2], 1.0)


# ---------------------------------------------------------------- terms, hand-checked


def test_one_neighbour_at_the_current_step():
    i, j = 6, 12
    nbr = np.zeros((K, F, 2), np.float32)
    nbr[0, -1] = centre(i, j)
    nm = np.zeros((K, F), bool)
    nm[0, -1] = True
    fm = run(cfg=MapConfig(horizon=P, terms={"neighbours"}), nbr=nbr, nbr_mask=nm)
    d = np.linalg.norm(centre(i, j))
    expected = -3.0 * ref_imp(d, True, 1.0)
    assert fm.terms.neighbours[i, j] == pytest.approx(expected, rel=1e-5)
    assert np.count_nonzero(fm.terms.neighbours) == 1
    assert fm.weights[i, j] == pytest.approx(5.0 + expected, rel=1e-5)


def test_neighbour_decay_with_time_and_accumulation():
    # The same cell at steps f-1 (weight 0.1) and f (weight 1), relative position fixed.
    obs = scene()["obs"]
    nbr = np.zeros((K, F, 2), np.float32)
    rel = np.array([-0.9, 0.5], np.float32)  # behind; at t=f it lands in cell of (-0.9+0, 0.5)
    nbr[0] = obs + rel
    nbr[0, -2] = nbr[0, -1]  # step f-1 in the same cell as step f (absolute position)
    nm = np.zeros((K, F), bool)
    nm[0, -2:] = True
    fm = run(cfg=MapConfig(horizon=P, terms={"neighbours"}, grid=GridConfig(x_min=-1.4, length=8.4)),
             nbr=nbr, nbr_mask=nm)
    d_now = np.linalg.norm(rel)
    d_prev = np.linalg.norm(nbr[0, -2] - obs[-2])  # 1.3 m back, 0.5 m across: behind
    expected = -3.0 * (ref_imp(d_now, False, 1.0) + 0.1 * ref_imp(d_prev, False, 1.0))
    assert fm.terms.neighbours.min() == pytest.approx(expected, rel=1e-5)
    assert np.count_nonzero(fm.terms.neighbours) == 1


def test_candidate_visits():
    cand = np.full((KC, P, 2), -50.0, np.float32)
    cand[0, 2] = cand[0, 3] = centre(10, 9)  # candidate 1: two steps in one cell -> +60
    cand[0, 4] = centre(12, 9)
    cand[1, :] = centre(20, 3)  # candidate 2: all 8 steps in one cell -> +120
    cand[2, 0] = centre(10, 9)  # candidate 3 masked out
    cm = np.array([True, True, False])
    fm = run(cfg=MapConfig(horizon=P, terms={"candidates"}), cand=cand, cand_mask=cm)
    phi = fm.terms.candidates
    assert phi[10, 9] == 60.0 and phi[12, 9] == 30.0 and phi[20, 3] == 120.0
    assert phi.sum() == 60 + 30 + 120
    fm1 = run(cfg=MapConfig(horizon=P, terms={"candidates"}, n_candidates=1), cand=cand, cand_mask=cm)
    assert fm1.terms.candidates[20, 3] == 0.0 and fm1.terms.candidates.sum() == 90


def test_five_candidates_use_the_extended_weights():
    cand = np.stack([np.tile(centre(5 * c + 1, 4), (P, 1)) for c in range(5)]).astype(np.float32)
    fm = run(cfg=MapConfig(horizon=P, terms={"candidates"}, n_candidates=5),
             cand=cand, cand_mask=np.ones(5, bool))
    got = [fm.terms.candidates[5 * c + 1, 4] / P for c in range(5)]
    np.testing.assert_allclose(got, [30, 15, 10, 7.5, 6], rtol=1e-6)


def _cells_on_segment(a, b, n=20001):
    t = np.linspace(0, 1, n)[:, None]
    pts = a + t * (b - a)
    return _cells_of_points(pts)


def _cells_of_points(pts):
    i = np.floor((pts[:, 0] - G.x_min) / G.cell).astype(int)
    j = np.floor((pts[:, 1] - G.y_min) / G.cell).astype(int)
    ok = (i >= 0) & (i < G.rows) & (j >= 0) & (j < G.cols)
    out = np.zeros(G.shape, bool)
    out[i[ok], j[ok]] = True
    return out


def test_obstacles_touch_rule_matches_sampled_reference():
    seg = np.array([[1.03, -1.17, 2.91, 0.63], [5.0, 5.0, 6.0, 6.0]], np.float32)  # 2nd masked
    circ = np.array([[4.47, -0.23, 0.29], [0.0, 0.0, 1.0]], np.float32)  # 2nd masked
    fm = run(cfg=MapConfig(horizon=P, terms={"obstacles"}), seg=seg, seg_mask=np.array([True, False]),
             circ=circ, circ_mask=np.array([True, False]))
    ang = np.linspace(0, 2 * np.pi, 400)
    rad = np.linspace(0, 0.29, 120)
    disc = (circ[0, :2] + (rad[:, None, None] * np.stack([np.cos(ang), np.sin(ang)], -1)[None])).reshape(-1, 2)
    ref = _cells_on_segment(seg[0, :2], seg[0, 2:]) | _cells_of_points(disc)
    np.testing.assert_array_equal(~fm.passable, ref)
    assert np.all(fm.weights == 5.0)  # obstacles never touch the finite weights
    # a diagonal wall must not leak for an 8-connected walker: every blocked row-step is
    # 4-connected (consecutive blocked cells of the wall share an edge).
    wall = _cells_on_segment(seg[0, :2], seg[0, 2:])
    for i in range(G.rows - 1):
        a, b = np.flatnonzero(wall[i]), np.flatnonzero(wall[i + 1])
        if len(a) and len(b):
            assert set(a) & set(b)


def test_obstacles_switch_off():
    circ = np.array([[3.0, 0.0, 0.35], [0, 0, 0]], np.float32)
    kw = dict(circ=circ, circ_mask=np.array([True, False]))
    assert not run(cfg=MapConfig(horizon=P, terms={"obstacles"}), **kw).passable.all()
    assert run(cfg=MapConfig(horizon=P, terms=set()), **kw).passable.all()


def test_linearity_band_hand_case():
    # start (0, 0) -> dest (2.9, 0); l = 5 -> half-width 0.05 * 2.9 = 0.145 m around the line:
    # the two columns touching y = 0 (8 and 9), rows 0..14 (x up to 3.0).
    cfg = MapConfig(horizon=P, terms={"linearity"})
    dest = np.array([2.9, 0.0], np.float32)
    fm = run(cfg=cfg, dest=dest, person=(np.float32(5.0), np.float32(0), np.float32(0)))
    expected = np.zeros(G.shape)
    expected[:15, 8:10] = 20.0
    np.testing.assert_array_equal(fm.terms.linearity, expected)
    # l = -1 (stationary) gives nothing; a larger l gives a superset; dest == start nothing.
    none = run(cfg=cfg, dest=dest, person=(np.float32(-1), np.float32(0), np.float32(0)))
    assert not none.terms.linearity.any()
    wide = run(cfg=cfg, dest=dest, person=(np.float32(20), np.float32(0), np.float32(0)))
    assert np.all(wide.terms.linearity >= fm.terms.linearity) and wide.terms.linearity.sum() > fm.terms.linearity.sum()
    np.testing.assert_array_equal(wide.terms.linearity[:15, 6:12] > 0, True)  # 0.58 m half-width
    same = run(cfg=cfg, dest=np.zeros(2, np.float32), person=(np.float32(20), np.float32(0), np.float32(0)))
    assert not same.terms.linearity.any()


def test_speed_radius():
    cfg = MapConfig(horizon=P, terms={"speed"})
    fm = run(cfg=cfg, person=(np.float32(0), np.float32(0.25), np.float32(0)))  # radius 2.0 m
    c = np.asarray(G.centres())
    np.testing.assert_array_equal(fm.terms.speed, np.where(np.linalg.norm(c, axis=-1) <= 2.0, 10.0, 0.0))
    assert fm.terms.speed[9, 9] == 10.0 and fm.terms.speed[10, 9] == 0.0  # 1.90 m in, 2.10 m out


def test_min_distance_uses_last_seen_position():
    nbr = np.zeros((K, F, 2), np.float32)
    nbr[0, :] = [6.0, -1.0]  # stale positions far away
    nbr[0, -2] = [2.0, 0.6]  # last seen at step f-1
    nbr[1, -1] = [2.0, 0.6]  # a second neighbour at the same place: eta is not doubled
    nm = np.zeros((K, F), bool)
    nm[0, :-1] = True
    nm[1, -1] = True
    cfg = MapConfig(horizon=P, terms={"min_distance"})
    fm = run(cfg=cfg, nbr=nbr, nbr_mask=nm, person=(np.float32(0), np.float32(0), np.float32(0.3)))
    expected = np.zeros(G.shape)
    expected[9:11, 11:13] = -10.0  # centres (1.9|2.1, 0.5|0.7), 0.14 m away; the next ring 0.32 m
    np.testing.assert_array_equal(fm.terms.min_distance, expected)
    off = run(cfg=cfg, nbr=nbr, nbr_mask=nm, person=(np.float32(0), np.float32(0), np.float32(0)))
    assert not off.terms.min_distance.any()  # d = 0 (alone in the history) switches it off


def test_destination_hand_values_and_masks():
    obs = scene()["obs"]  # start (-2.8, 0), now (0, 0)
    cfg = MapConfig(horizon=12)
    np.testing.assert_allclose(constant_speed_point(obs, 12), [2.8 * 12 / 7, 0.0], rtol=1e-6)
    dcs = np.array([4.8, 0.0])
    cand = np.zeros((3, 12, 2), np.float32)
    cand[:, -1] = [[3.0, 0.0], [2.0, 1.0], [1.0, -1.0]]
    ends = cand[:, -1]
    w = np.array([0.3, 0.15, 0.1])
    full = (w @ ends + 0.8 * dcs) / 1.35
    np.testing.assert_allclose(predict_destination(PARAMS, cfg, obs, cand, np.ones(3, bool)), full, rtol=1e-5)
    m = np.array([True, False, True])
    part = (w[m] @ ends[m] + 0.8 * dcs) / (w[m].sum() + 0.8)
    np.testing.assert_allclose(predict_destination(PARAMS, cfg, obs, cand, m), part, rtol=1e-5)
    raw = w @ ends + 0.8 * dcs
    np.testing.assert_allclose(
        predict_destination(PARAMS, cfg.replace(normalise_destination=False), obs, cand, np.ones(3, bool)),
        raw, rtol=1e-5)
    one = (0.3 * ends[0] + 0.8 * dcs) / 1.1
    np.testing.assert_allclose(
        predict_destination(PARAMS, cfg.replace(n_candidates=1), obs, cand, np.ones(3, bool)), one, rtol=1e-5)
    with jax.debug_nans(True):
        none = predict_destination(PARAMS, cfg, obs, cand, np.zeros(3, bool))
    np.testing.assert_allclose(none, dcs, rtol=1e-5)
    # a front-padded short track (3 real steps, padding repeats the first): same rate
    short = np.concatenate([np.tile(obs[-3], (F - 3, 1)), obs[-3:]]).astype(np.float32)
    np.testing.assert_allclose(constant_speed_point(short, 12, 3), dcs, rtol=1e-5)
    np.testing.assert_allclose(constant_speed_point(short, 12, 1), short[-1], atol=1e-6)
    # differentiable in the weights: dD/dwcs = (Dcs - D) / sum(w)
    g = jax.grad(lambda p: predict_destination(p, cfg, obs, cand, np.ones(3, bool))[0])(PARAMS)
    assert g.dest_w[-1] == pytest.approx((dcs[0] - full[0]) / 1.35, rel=1e-4)
    assert g.dest_w[0] == pytest.approx((ends[0, 0] - full[0]) / 1.35, rel=1e-4)
    assert np.all(np.asarray(g.dest_w[3:5]) == 0)
    batched = predict_destinations(PARAMS, cfg, np.stack([obs, obs]), np.stack([cand, cand]),
                                   np.stack([np.ones(3, bool), m]))
    np.testing.assert_allclose(batched, [full, part], rtol=1e-5)


# ---------------------------------------------------------------- whole map


def _busy_scene():
    rng = np.random.default_rng(3)
    nbr = (rng.uniform([0, -1.6], [6.5, 1.6], (K, F, 2))).astype(np.float32)
    nm = rng.uniform(size=(K, F)) < 0.7
    cand = np.cumsum(rng.normal([0.4, 0.0], 0.1, (KC, P, 2)), axis=1).astype(np.float32)
    return scene(
        nbr=nbr, nbr_mask=nm, person=(np.float32(6.0), np.float32(0.35), np.float32(0.5)),
        seg=np.array([[4.0, -1.0, 4.5, 0.3], [0, 0, 0, 0]], np.float32), seg_mask=np.array([True, False]),
        circ=np.array([[2.0, 1.2, 0.3], [0, 0, 0]], np.float32), circ_mask=np.array([True, False]),
        cand=cand, cand_mask=np.array([True, True, True]), dest=cand[:, -1].mean(0),
    )


def test_weights_are_w0_plus_terms_and_switching_a_term_off_removes_exactly_it():
    s = _busy_scene()
    full = run(**s)
    assert all(np.any(t != 0) for t in full.terms)  # every finite term is active here
    np.testing.assert_allclose(full.weights, 5.0 + sum(full.terms), rtol=1e-6)
    assert not full.passable.all() and full.has_target
    for name in MapTerms._fields:
        off = run(cfg=CFG.without(name), **s)
        np.testing.assert_allclose(off.weights, full.weights - getattr(full.terms, name), rtol=1e-5, atol=1e-5)
        assert not getattr(off.terms, name).any()
        for other in MapTerms._fields:
            if other != name:
                np.testing.assert_array_equal(getattr(off.terms, other), getattr(full.terms, other))
        np.testing.assert_array_equal(off.passable, full.passable)
    no_obs = run(cfg=CFG.without("obstacles"), **s)
    assert no_obs.passable.all()
    np.testing.assert_array_equal(no_obs.weights, full.weights)
    no_dest = run(cfg=CFG.without("destination"), **s)
    assert not no_dest.has_target
    np.testing.assert_array_equal(no_dest.weights, full.weights)
    # the literal eq. 13 map
    lit = np.asarray(with_infinities(jax.tree.map(jnp.asarray, full)))
    ti, tj = full.target_ij
    assert lit[ti, tj] == np.inf
    assert np.all(lit[~full.passable & (np.arange(G.rows)[:, None] != ti)] == -np.inf)


def test_no_nans_on_degenerate_inputs():
    still = np.zeros((F, 2), np.float32)
    s = scene(obs=still, person=(np.float32(-1), np.float32(0), np.float32(0)), dest=np.zeros(2, np.float32))
    s["dest"] = np.asarray(predict_destination(PARAMS, CFG, still, s["cand"], s["cand_mask"]))
    with jax.debug_nans(True):
        fm = run(**s)
        g = jax.jit(jax.grad(lambda p: single(p, CFG, **scene(obs=still)).weights.sum()))(PARAMS)
    assert np.all(np.isfinite(fm.weights)) and fm.passable.all()
    np.testing.assert_array_equal(fm.weights, 5.0)
    assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree.leaves(g))
    np.testing.assert_array_equal(fm.target_ij, [0, 9])


def test_batch_matches_single_maps_with_different_masks():
    a = _busy_scene()
    b = dict(a, nbr_mask=np.zeros((K, F), bool), cand_mask=np.array([False, True, False]),
             seg_mask=np.array([False, False]), person=(np.float32(-1), np.float32(0.1), np.float32(2.0)))
    c = dict(a, circ_mask=np.array([False, False]), nbr_mask=np.ones((K, F), bool),
             dest=np.array([6.0, -1.0], np.float32))
    batch = {k: (tuple(np.stack([x[k][i] for x in (a, b, c)]) for i in range(3)) if k == "person"
                 else np.stack([x[k] for x in (a, b, c)])) for k in a}
    out = jax.tree.map(np.asarray, jax.jit(functools.partial(build_map, PARAMS, CFG))(**batch))
    assert out.weights.shape == (3,) + G.shape
    for n, s in enumerate((a, b, c)):
        single = run(**s)
        for x, y in zip(jax.tree.leaves(out), jax.tree.leaves(single)):
            np.testing.assert_allclose(x[n], y, rtol=1e-6, atol=1e-6)


def test_maps_for_batch_composes_the_stage():
    from pfmap_jax.maps.personality import personality
    from pfmap_jax.maps.query import maps_for_batch
    from pfmap_jax.types import Batch

    a = _busy_scene()
    B, L = 2, 12
    rng = np.random.default_rng(1)
    hist = np.concatenate([np.cumsum(rng.normal([0.3, 0], 0.05, (B, L - F, 2)), 1) - 6.0,
                           np.stack([a["obs"]] * B)], axis=1).astype(np.float32)
    batch = Batch(
        obs=np.stack([a["obs"]] * B), fut=np.zeros((B, P, 2), np.float32), fut_known=np.zeros(B, bool),
        nbr=np.stack([a["nbr"]] * B), nbr_mask=np.stack([a["nbr_mask"], np.zeros((K, F), bool)]),
        hist=hist, hist_mask=np.ones((B, L), bool), hist_nn=np.full((B, L), 0.8, np.float32),
        seg=np.stack([a["seg"]] * B), seg_mask=np.stack([a["seg_mask"]] * B),
        circ=np.stack([a["circ"]] * B), circ_mask=np.stack([a["circ_mask"]] * B),
        origin=np.zeros((B, 2)), rotation=np.tile(np.eye(2), (B, 1, 1)), scene=np.array(["x", "x"]),
        start_frame=np.zeros(B, int), agent_id=np.arange(B), obs_steps=np.array([F, 4]),
        nbr_fut=np.zeros((B, K, P, 2)), nbr_fut_mask=np.zeros((B, K, P), bool),
    )
    cand = np.stack([a["cand"]] * B)
    cm = np.array([[True, True, True], [True, False, False]])
    fm, dest, person = maps_for_batch(PARAMS, CFG, batch, cand, cm)
    for n in range(B):
        pn = personality(hist[n], batch.hist_mask[n], batch.hist_nn[n], f=F)
        np.testing.assert_allclose([x[n] for x in person], pn, rtol=1e-5)
        dn = predict_destination(PARAMS, CFG, batch.obs[n], cand[n], cm[n], batch.obs_steps[n])
        np.testing.assert_allclose(dest[n], dn, rtol=1e-5)
        single = run(**dict(a, nbr_mask=batch.nbr_mask[n], person=tuple(pn), cand_mask=cm[n], dest=dn))
        np.testing.assert_allclose(fm.weights[n], single.weights, rtol=1e-5, atol=1e-5)


# ---------------------------------------------------------------- the exact disc test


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
    t = np.asarray(jax.jit(sqrt_threshold)(jnp.asarray(d)))
    assert np.all(t[d < 0] == -1.0)
    sel = (d >= 0) & (d > 2.0 ** -60)
    dp, tp = d[sel], t[sel]
    with np.errstate(over="ignore", invalid="ignore"):
        assert np.all(np.sqrt(tp) <= dp)
        nxt = np.nextafter(tp, np.float32(np.inf))
        assert np.all((np.sqrt(nxt) > dp) | (tp == np.inf))
    assert float(sqrt_threshold(jnp.float32(np.nan))) == -1.0  # no x passes, as sqrt(x) <= nan


def test_sqrt_threshold_equivalence_inside_xla():
    """``sqrt(x) <= d  ==  x <= T(d)`` as XLA evaluates both (denormals flushed), for x a few
    ulps either side of T(d) and x = 0, for every d of the previous test."""
    d = jnp.asarray(_threshold_inputs())

    @jax.jit
    def check(d):
        t = sqrt_threshold(d)
        tb = jax.lax.bitcast_convert_type(jnp.maximum(t, 0.0), jnp.int32)
        ok = jnp.ones(d.shape, bool)
        for k in range(-3, 4):
            x = jax.lax.bitcast_convert_type(jnp.maximum(tb + k, 0), jnp.float32)
            ok &= (jnp.sqrt(x) <= d) == (x <= t)
        return ok & ((jnp.sqrt(jnp.float32(0)) <= d) == (0 <= t))

    assert bool(jnp.all(check(d)))
