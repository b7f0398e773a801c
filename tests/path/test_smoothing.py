"""Any-angle shortcutting, the recent-velocity D_cs and candidate speed matching."""
import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings, strategies as st

from pfmap_jax.grid import GridConfig
from pfmap_jax.maps.destination import recent_velocity_point
from pfmap_jax.models.pfmap import speed_matched
from pfmap_jax.path import cell_cost, distance_to_target
from pfmap_jax.path.shortcut import N_MAX, batch_shortcut, batch_shortcut_paths, segment_cost
from pfmap_jax.path.walk import batch_paths, cell_vertices, descend

GRID = GridConfig()

# The functions under test, jitted once here (fixed shapes): run eagerly, every primitive of
# their bodies compiles on its own for each new shape, hundreds of small compilations per test.
_paths = jax.jit(lambda *a: (batch_shortcut_paths(*a, GRID, 12)[0], batch_paths(*a, GRID, 12)[0]))
_shortcut = jax.jit(lambda v, n, c: batch_shortcut(v, n, c, GRID))
_segment_cost = jax.jit(lambda a, b, c: segment_cost(a, b, lambda f: c.reshape(-1)[f], GRID, 12))


@jax.jit
def _path(weights, passable, start, end):
    """One grid's cost, distances and full-length descent: (cost [1, H, W], dist [1, H, W],
    verts [1, N_MAX, 2], n [1], fits [1], reached [1])."""
    cost = cell_cost(weights, passable, 1.0)[None]
    ti, tj, _ = GRID.cell_of(end)
    dist, _ = distance_to_target(cost[0], jnp.stack([ti, tj]), cell=GRID.cell)
    cells, length, reached, _ = descend(dist[None], cost, start[None], end[None], GRID, GRID.rows * GRID.cols)
    n = jnp.maximum(length, 2)
    return cost, dist[None], cell_vertices(cells, length, start[None], end[None], GRID, N_MAX), n, n <= N_MAX, reached


def _dist_to_line(pts, a, b):
    d = (b - a) / np.linalg.norm(b - a)
    rel = pts - a
    return np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0])


def test_flat_map_gives_the_straight_line():
    w = jnp.full(GRID.shape, 5.0)
    ok = jnp.ones(GRID.shape, bool)
    start, end = jnp.array([0.0, 0.0]), jnp.array([5.3, 1.45])
    cost, dist, _, _, _, reached = _path(w, ok, start, end)
    assert bool(reached[0])
    traj, grid_traj = (np.asarray(x[0]) for x in _paths(dist, cost, start[None], end[None]))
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
    cost, _, verts, n, fits, reached = _path(w, ok, start, end)
    if not bool(reached[0]):
        return
    assert bool(fits[0])
    kept = np.asarray(_shortcut(verts, n, cost)[0])
    orig = np.asarray(verts[0])[: int(n[0])]
    cost = cost[0]
    # segment costs of a whole padded [96, 2] polyline (one shape: one compilation), cut to
    # the segments of v's own length (segment_cost is per segment)
    pad = lambda v: np.concatenate([v, np.repeat(v[-1:], 96 - len(v), axis=0)])  # noqa: E731
    seg = lambda v: np.asarray(_segment_cost(jnp.asarray(pad(v)[:-1]), jnp.asarray(pad(v)[1:]), cost))[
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
