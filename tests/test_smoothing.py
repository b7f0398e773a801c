"""Any-angle shortcutting, the recent-velocity D_cs and candidate speed matching."""
import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings, strategies as st

from pfmap_jax.grid import GridConfig
from pfmap_jax.maps.destination import recent_velocity_point
from pfmap_jax.models.pfmap import speed_matched
from pfmap_jax.path import cell_cost, distance_to_target, extract_path, walk_path
from pfmap_jax.path.smoothing import path_vertices, segment_cost, shortcut, shortcut_walk

GRID = GridConfig()

# The functions under test, jitted once here (fixed shapes): run eagerly, every primitive of
# their bodies compiles on its own for each new shape, hundreds of small compilations per test.
_shortcut_walk = jax.jit(shortcut_walk, static_argnames=("grid", "p"))
_path_vertices = jax.jit(path_vertices, static_argnames=("grid", "n_max"))
_shortcut = jax.jit(shortcut, static_argnames=("grid",))
_segment_cost = jax.jit(segment_cost, static_argnames=("grid", "samples"))


def _path(weights, passable, start, end):
    cost = cell_cost(weights, passable, 1.0)
    si, sj, _ = GRID.cell_of(start)
    ti, tj, _ = GRID.cell_of(end)
    dist, _ = distance_to_target(cost, jnp.stack([ti, tj]), cell=GRID.cell)
    cells, length, reached = extract_path(dist, cost, jnp.stack([si, sj]), jnp.stack([ti, tj]), cell=GRID.cell)
    return cost, cells, length, reached


def _dist_to_line(pts, a, b):
    d = (b - a) / np.linalg.norm(b - a)
    rel = pts - a
    return np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0])


def test_flat_map_gives_the_straight_line():
    w = jnp.full(GRID.shape, 5.0)
    ok = jnp.ones(GRID.shape, bool)
    start, end = jnp.array([0.0, 0.0]), jnp.array([5.3, 1.45])
    cost, cells, length, reached = _path(w, ok, start, end)
    assert bool(reached)
    traj = np.asarray(_shortcut_walk(cells, length, start, end, cost, GRID, 12))
    grid_traj = np.asarray(walk_path(cells, length, start, end, GRID, 12))
    assert _dist_to_line(traj, np.zeros(2), np.asarray(end)).max() < 1e-4
    assert _dist_to_line(grid_traj, np.zeros(2), np.asarray(end)).max() > 0.1  # the 8-connected path is not
    np.testing.assert_allclose(traj[-1], end, atol=1e-6)
    steps = np.linalg.norm(np.diff(np.vstack([[0, 0], traj]), axis=0), axis=1)
    np.testing.assert_allclose(steps, steps.mean(), rtol=1e-4)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_shortcut_never_costs_more_and_avoids_obstacles(seed):
    rng = np.random.default_rng(seed)
    w = jnp.asarray(rng.uniform(-10, 60, GRID.shape), jnp.float32)
    ok = rng.uniform(size=GRID.shape) > 0.15
    ok[0, 9] = True
    end_ij = (int(rng.integers(10, GRID.rows)), int(rng.integers(0, GRID.cols)))
    ok[end_ij] = True
    ok = jnp.asarray(ok)
    start = jnp.array([0.0, 0.0])
    end = GRID.centre_of(*end_ij)
    cost, cells, length, reached = _path(w, ok, start, end)
    if not bool(reached):
        return
    verts, n, fits = _path_vertices(cells, length, start, end, GRID, 96)
    assert bool(fits)
    kept = np.asarray(_shortcut(verts, n, cost, GRID))
    orig = np.asarray(verts)[: int(n)]
    # segment costs of a whole padded [96, 2] polyline (one shape: one compilation), cut to
    # the segments of v's own length (segment_cost is per segment)
    pad = lambda v: np.concatenate([v, np.repeat(v[-1:], 96 - len(v), axis=0)])  # noqa: E731
    seg = lambda v: np.asarray(_segment_cost(jnp.asarray(pad(v)[:-1]), jnp.asarray(pad(v)[1:]), cost, GRID, 12))[
        : len(v) - 1]  # noqa: E731
    # no segment the shortcut introduced crosses a blocked cell (the path's own edges may
    # graze one at a cell corner: the exact start point lies on a cell border)
    edges = {(tuple(a), tuple(b)) for a, b in zip(orig[:-1], orig[1:])}
    for a, b, c in zip(kept[:-1], kept[1:], seg(kept)):
        assert np.isfinite(c) or (tuple(a), tuple(b)) in edges or np.allclose(a, b)
    # cost comparison where the path's own edges are finitely priced: an edge that grazes a
    # blocked cell's corner is infinite under segment_cost, and dropping it from the sum made
    # the original look cheaper than it is (seed 433)
    c_orig = seg(orig)
    if np.isfinite(c_orig).all():
        assert seg(kept).sum() <= c_orig.sum() * (1 + 1e-4) + 1e-5
    np.testing.assert_allclose(kept[0], start)
    np.testing.assert_allclose(kept[-1], end, atol=1e-6)


def test_recent_velocity_point():
    obs = jnp.array([[-7.0, 0.0], [-6.0, 0.0], [-5.0, 0.0], [-4.0, 0.0], [-3.0, 0.0], [-2.0, 0.0], [-1.2, 0.1], [0.0, 0.0]])
    np.testing.assert_allclose(recent_velocity_point(obs, 12, 1), [12 * 1.2, -12 * 0.1], rtol=1e-6)
    np.testing.assert_allclose(recent_velocity_point(obs, 12, 2), [12.0, 0.0], atol=1e-5)
    # a front-padded track with one real step: no displacement, stays put
    np.testing.assert_allclose(recent_velocity_point(obs * 0, 12, 2, obs_steps=1), [0.0, 0.0])


def test_speed_matched_rescales_to_the_query_speed():
    obs = np.zeros((1, 8, 2))
    obs[0, :, 0] = np.arange(-7, 1) * 0.5  # 0.5 m per step
    cand = np.zeros((1, 2, 3, 2))
    cand[0, 0, :, 0] = [1.0, 2.0, 3.0]  # 1 m per step -> halved
    cand[0, 1] = 0.0  # standing still: unchanged
    out = speed_matched(cand, obs, m=2)
    np.testing.assert_allclose(out[0, 0, :, 0], [0.5, 1.0, 1.5])
    np.testing.assert_allclose(out[0, 1], 0.0)


def test_residual_candidates_add_the_velocity_difference():
    from pfmap_jax.data.database import from_batch
    from pfmap_jax.data.windows import WindowConfig, scene_batch
    from pfmap_jax.matching import build_matcher
    from pfmap_jax.matching.candidates import candidates

    b = scene_batch("hotel", "test", WindowConfig(pred_len=8))
    b = b.take(np.arange(0, b.size, 50))
    db = from_batch(b)
    m = build_matcher(db.descriptor, n_reps=4)
    plain, ok, res, _ = candidates(b, db, m, 1, mode="exact")
    resid, _, _, _ = candidates(b, db, m, 1, mode="exact", residual=True)
    assert np.allclose(res[:, 0], 0.0, atol=1e-3)  # each query finds itself first
    np.testing.assert_allclose(resid, plain, atol=1e-5)  # same velocity: no change
    q = b._replace(obs=b.obs * 1.02)  # a slightly faster copy still matches itself
    p2, _, _, _ = candidates(q, db, m, 1, mode="exact")
    q2, _, _, _ = candidates(q, db, m, 1, mode="exact", residual=True)
    np.testing.assert_allclose(p2, plain, atol=1e-6)  # same matches as before
    v = b.obs[:, -1] - b.obs[:, -2]
    t = np.arange(1, 9)[:, None]
    np.testing.assert_allclose(q2[:, 0], plain[:, 0] + t * (0.02 * v)[:, None, :], atol=1e-4)
