"""Sample metrics of issue 12 (pfmap_jax.harness: distribution, collisions, categories):
best-of-k, KDE NLL, TrajNet++ collisions and types, checked against SciPy and against small
independent re-implementations of the published rules."""
import math

import jax
import numpy as np
import pytest
from scipy.stats import gaussian_kde, multivariate_normal

from pfmap_jax.errors import DataError
from pfmap_jax.harness import categories as cat
from pfmap_jax.harness import collisions as col
from pfmap_jax.harness import distribution as dist

RNG_SEED = 12


# --------------------------------------------------------------------------- references


def ref_collision(rows1, rows2, radius=0.1, parts=2):
    """TrajNet++ collision() on rows (frame, x, y), written out independently: restrict
    both paths to the frames they share, walk consecutive shared entries, compare the
    (parts + 1) evenly spaced points of the two segments pairwise."""
    shared = {r[0] for r in rows1} & {r[0] for r in rows2}
    a = [r for r in rows1 if r[0] in shared]
    c = [r for r in rows2 if r[0] in shared]
    for i in range(len(a) - 1):
        for q in range(parts + 1):
            lam = q / parts
            pa = (a[i][1] + (a[i + 1][1] - a[i][1]) * lam, a[i][2] + (a[i + 1][2] - a[i][2]) * lam)
            pc = (c[i][1] + (c[i + 1][1] - c[i][1]) * lam, c[i][2] + (c[i + 1][2] - c[i][2]) * lam)
            if q == parts:
                pa, pc = (a[i + 1][1], a[i + 1][2]), (c[i + 1][1], c[i + 1][2])
            if math.hypot(pa[0] - pc[0], pa[1] - pc[1]) <= 2 * radius:
                return True
    return False


def rows(path, mask=None):
    return [(t, float(x), float(y)) for t, (x, y) in enumerate(path) if mask is None or mask[t]]


def ref_collisions(pred, others, mask):
    """[B, k] by loops: sample j of b against every other n (others [B, K, p, 2] shared)."""
    b, k = pred.shape[:2]
    out = np.zeros((b, k), bool)
    for i in range(b):
        for j in range(k):
            out[i, j] = any(ref_collision(rows(pred[i, j]), rows(others[i, n], mask[i, n]))
                            for n in range(others.shape[1]))
    return out


def ref_col_pred(window_id, pred):
    b, k = pred.shape[:2]
    out = np.zeros((b, k), bool)
    for i in range(b):
        mates = [n for n in range(b) if n != i and window_id[n] == window_id[i]]
        for j in range(k):
            out[i, j] = any(ref_collision(rows(pred[i, j]), rows(pred[n, j])) for n in mates)
    return out


def ref_kde_nll(samples, truth, lower=-20.0):
    """Trajectron++ compute_kde_nll per agent with scipy.stats.gaussian_kde."""
    out = []
    for b in range(samples.shape[0]):
        ll = [max(gaussian_kde(samples[b, :, t].T).logpdf(truth[b, t])[0], lower) for t in range(truth.shape[1])]
        out.append(-np.mean(ll))
    return np.array(out)


def ref_jittered_logpdf(pts, x, min_var=dist.KDE_MIN_VAR, lower=-20.0):
    """The documented jitter rule in plain NumPy: Scott kernel C, plus max(0, floor - lam_min) I."""
    s = len(pts)
    c = np.cov(pts.T, ddof=1) * s ** (-1 / 3) if s > 1 else np.zeros((2, 2))
    lam = np.linalg.eigvalsh(c)[0]
    c = c + max(0.0, min_var - lam) * np.eye(2)
    dens = np.mean([multivariate_normal(mean=p, cov=c).pdf(x) for p in pts])
    return max(np.log(dens), lower)


def ref_type_flags(obs, fut, nobs, nobs_m, nfut, nfut_m, stride=3):
    """TrajNet++ get_type's tests for one agent, on a scene with NaN for absent neighbours
    (trajnetplusplustools interactions.py: check_interaction choice 'pos', check_group)."""
    f = len(obs)
    path = np.concatenate([obs, fut])
    neigh = np.concatenate([nobs, nfut], axis=1)
    m = np.concatenate([nobs_m, nfut_m], axis=1)
    neigh = np.where(m[..., None], neigh, np.nan)  # [K, T, 2]
    with np.errstate(invalid="ignore"):
        vel = path[f:] - path[f - stride:len(path) - stride]
        head = np.degrees(np.arctan2(vel[:, 1], vel[:, 0]))
        rel = neigh[:, f:] - path[None, f:]
        bear = np.degrees(np.arctan2(rel[..., 1], rel[..., 0]))
        theta = (bear - head[None]) % 360
        d = np.linalg.norm(rel, axis=-1)
        shifted = np.where(theta > 180, theta - 360, theta)
        cone = np.any((-15 < shifted) & (shifted <= 15) & (d < 5))
        side = ((45 < theta) & (theta <= 135) & (d < 5)) | ((225 < theta) & (theta <= 315) & (d < 5))
        dall = np.linalg.norm(neigh - path[None], axis=-1)
        group = np.any(np.any(side, axis=1) & (dall.mean(axis=1) < 0.8) & (dall.std(axis=1) < 0.2))
    static = np.linalg.norm(path[-1] - path[0]) < 1.0
    linear = np.linalg.norm(obs[-1] + len(fut) * (obs[-1] - obs[-2]) - fut[-1]) < 1.0
    return static, linear, cone, group


# --------------------------------------------------------------------------- fixtures


def arc(n, radius=4.0, step=0.48, start=0.0, centre=(0.0, 4.0)):
    """n positions walking counter-clockwise on a circle at `step` metres per frame."""
    ang = -math.pi / 2 + start + np.arange(n) * step / radius
    return np.stack([centre[0] + radius * np.cos(ang), centre[1] + radius * np.sin(ang)], -1)


def random_scene(rng, b=24, k=3, kk=4, p=8):
    pred = rng.uniform(-1.0, 1.0, (b, 1, 1, 2)) + np.cumsum(rng.normal(0, 0.15, (b, k, p, 2)), axis=2)
    others = pred[:, :1] + rng.normal(0, 0.35, (b, kk, p, 2))
    mask = rng.uniform(size=(b, kk, p)) < 0.6
    mask[0] = False  # an agent without neighbours in the future
    mask[1, :, 1:] = False  # single common frames only
    return pred, others, mask


# --------------------------------------------------------------------------- best of k


def test_min_of_k_takes_ade_and_fde_minima_at_different_samples():
    truth = np.zeros((1, 3, 2))
    truth[0, :, 0] = [1.0, 2.0, 3.0]
    samples = np.repeat(truth[:, None], 3, axis=1)
    samples[0, 0, :, 1] = [0.1, 0.1, 0.9]  # ADE 0.367, FDE 0.9: best ADE
    samples[0, 1, :, 1] = [1.0, 1.0, 0.2]  # ADE 0.733, FDE 0.2: best FDE
    samples[0, 2, :, 1] = [1.0, 1.0, 1.0]  # worst on both
    ade, fde = dist.min_of_k(samples, truth)
    np.testing.assert_allclose(ade, [1.1 / 3], rtol=1e-6)
    np.testing.assert_allclose(fde, [0.2], rtol=1e-6)
    # k = 1: the plain ADE / FDE
    ade1, fde1 = dist.min_of_k(samples[:, 2:], truth)
    np.testing.assert_allclose(ade1, [1.0], rtol=1e-6)
    np.testing.assert_allclose(fde1, [1.0], rtol=1e-6)
    assert "per scene" in dist.SGAN_MIN_NOTE and "independent" in dist.MIN_OF_K_RULE
    assert "\n" not in dist.MIN_OF_K_RULE + dist.SGAN_MIN_NOTE


def test_min_of_k_matches_numpy_and_is_below_the_scene_minimum():
    rng = np.random.default_rng(RNG_SEED)
    samples = rng.normal(size=(6, 5, 4, 2))
    truth = rng.normal(size=(6, 4, 2))
    err = np.linalg.norm(samples - truth[:, None], axis=-1)
    ade, fde = dist.min_of_k(samples, truth)
    np.testing.assert_allclose(ade, err.mean(-1).min(-1), rtol=1e-5)
    np.testing.assert_allclose(fde, err[..., -1].min(-1), rtol=1e-5)
    # Social-GAN's per-scene minimum (one sample index for all 6 agents) is never smaller
    assert np.sum(ade) <= err.mean(-1).sum(0).min() + 1e-5


# --------------------------------------------------------------------------- KDE


def _kde_case(rng, b=4, s_all=20, s=12, p=5):
    """Anisotropic Gaussian clouds per step, a random subsample of s of them, truths near and
    far (the far ones hit the -20 clip)."""
    cov_root = rng.normal(0, 0.4, (b, p, 2, 2))
    pts = rng.normal(size=(b, s_all, p, 2))
    samples = np.einsum("btij,bstj->bsti", cov_root, pts) + rng.normal(0, 3, (b, 1, p, 2))
    keep = rng.choice(s_all, size=s, replace=False)
    samples = samples[:, keep]
    truth = samples.mean(1) + rng.normal(0, 0.5, (b, p, 2))
    truth[0, -1] += 30.0  # far out: clipped at -20
    return samples, truth


def test_kde_nll_matches_scipy_gaussian_kde_in_float64():
    rng = np.random.default_rng(RNG_SEED)
    samples, truth = _kde_case(rng)
    want = ref_kde_nll(samples, truth)
    with jax.enable_x64(True):
        got = dist.kde_nll(samples, truth)
        assert got.dtype == np.float64
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-9)
    assert gaussian_kde(samples[0, :, -1].T).logpdf(truth[0, -1])[0] < -20.0  # the clip was used


def test_kde_nll_matches_scipy_in_float32_to_1e4():
    rng = np.random.default_rng(RNG_SEED + 1)
    samples, truth = _kde_case(rng)
    got = dist.kde_nll(samples.astype(np.float32), truth.astype(np.float32))
    assert got.dtype == np.float32
    np.testing.assert_allclose(np.asarray(got), ref_kde_nll(samples, truth), rtol=1e-4, atol=1e-4)


def test_kde_degenerate_samples_use_the_documented_jitter():
    floor = dist.KDE_MIN_VAR
    p = 3
    truth = np.zeros((4, p, 2))
    samples = np.zeros((4, 20, p, 2))
    # row 0: standing agent, every sample at the truth: kernel floor * I
    # row 1: collinear samples (singular covariance) on the x axis, truth 5 cm off the line
    samples[1, :, :, 0] = np.linspace(-1, 1, 20)[:, None]
    truth[1, :, 1] = 0.05
    # row 2: near-degenerate, collinear plus 1e-6 m of noise across the line
    samples[2] = samples[1]
    samples[2, :, :, 1] = np.random.default_rng(3).normal(0, 1e-6, (20, p))
    truth[2] = truth[1]
    # row 3: thin but above the floor in every direction: SciPy's kernel exactly
    samples[3] = samples[1]
    samples[3, :, :, 1] = np.random.default_rng(4).normal(0, 0.03, (20, p))
    truth[3] = truth[1]
    with jax.enable_x64(True):
        got = np.asarray(dist.kde_nll(samples, truth))
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got[0], math.log(2 * math.pi * floor), rtol=1e-12)
    want1 = -np.mean([ref_jittered_logpdf(samples[1, :, t], truth[1, t]) for t in range(p)])
    np.testing.assert_allclose(got[1], want1, rtol=1e-9)
    want2 = -np.mean([ref_jittered_logpdf(samples[2, :, t], truth[2, t]) for t in range(p)])
    np.testing.assert_allclose(got[2], want2, rtol=1e-9)
    np.testing.assert_allclose(got[2], got[1], rtol=1e-3)  # continuous at the degenerate limit
    lam = np.linalg.eigvalsh(np.cov(samples[3, :, 0].T) * 20 ** (-1 / 3))[0]
    assert lam > floor  # so the rule adds nothing and SciPy applies
    np.testing.assert_allclose(got[3], ref_kde_nll(samples[3:], truth[3:])[0], rtol=1e-9)
    # float32 too: finite, and the standing agent gives the same closed form
    got32 = np.asarray(dist.kde_nll(samples.astype(np.float32), truth.astype(np.float32)))
    assert np.all(np.isfinite(got32))
    np.testing.assert_allclose(got32[:3], got[:3], rtol=1e-3)


def test_kde_single_sample_is_a_jitter_only_kernel():
    rng = np.random.default_rng(5)
    samples = rng.normal(size=(3, 1, 4, 2)) * 0.01
    truth = np.zeros((3, 4, 2))
    with jax.enable_x64(True):
        got = np.asarray(dist.kde_nll(samples, truth))
    want = [-np.mean([ref_jittered_logpdf(samples[b, :, t], truth[b, t]) for t in range(4)]) for b in range(3)]
    np.testing.assert_allclose(got, want, rtol=1e-9)
    # the clip bounds the NLL at 20 for a single sample far away
    assert float(dist.kde_nll(samples + 10.0, truth)[0]) == pytest.approx(20.0)


# --------------------------------------------------------------------------- collisions


def test_collision_hand_cases():
    p = 4
    pred = np.zeros((1, 1, p, 2))
    pred[0, 0, :, 0] = [-1.5, -0.5, 0.5, 1.5]  # walking along +x, 1 m per frame
    others = np.zeros((1, 6, p, 2))
    mask = np.ones((1, 6, p), bool)
    # 0: head-on, 5 cm to the side: only the midpoints of segment 1 -> 2 come within 0.2 m
    others[0, 0, :, 0] = [1.5, 0.5, -0.5, -1.5]
    others[0, 0, :, 1] = 0.05
    # 1: the same without frame 2: segments 0 -> 1 and 1 -> 3 never come close
    others[0, 1] = others[0, 0]
    mask[0, 1, 2] = False
    # 2: at the same place, but sharing a single frame only: no segment, no collision
    others[0, 2] = pred[0, 0]
    mask[0, 2] = [False, False, True, False]
    # 3: present at frames 0 and 3 only: one segment 0 -> 3, whose midpoints coincide
    others[0, 3, 0] = [-1.5, 2.0]
    others[0, 3, 3] = [1.5, -2.0]
    mask[0, 3] = [True, False, False, True]
    # 4: 0.21 m off at every frame: never within 0.2 m
    others[0, 4] = pred[0, 0] + [0.0, 0.21]
    # 5: absent everywhere, positions NaN
    others[0, 5] = np.nan
    mask[0, 5] = False
    for n, want in enumerate([True, False, False, True, False, False]):
        got = col.collisions(pred, others[:, n:n + 1], mask[:, n:n + 1])
        assert got.shape == (1, 1) and bool(got[0, 0]) is want, n
        assert ref_collisions(pred, others[:, n:n + 1], mask[:, n:n + 1])[0, 0] == want, n
    assert bool(col.collisions(pred, others, mask)[0, 0])  # any of the six
    # 0.2 m exactly counts (TrajNet++ compares with <=)
    touch = (pred[:, 0] + [0.0, 0.2])[:, None]
    with jax.enable_x64(True):
        assert bool(col.collisions(pred, touch, np.ones((1, 1, p), bool))[0, 0])


def test_collisions_match_the_trajnet_reimplementation_with_gaps():
    rng = np.random.default_rng(RNG_SEED)
    pred, others, mask = random_scene(rng)
    want = ref_collisions(pred, others, mask)
    assert 0.2 < want.mean() < 0.9  # both outcomes are exercised
    with jax.enable_x64(True):
        got = np.asarray(col.collisions(pred, others, mask))
    np.testing.assert_array_equal(got, want)
    got32 = np.asarray(col.collisions(pred.astype(np.float32), others.astype(np.float32), mask))
    np.testing.assert_array_equal(got32, want)
    assert not got[0].any() and not got[1].any()
    # per-sample others [B, k, K, p, 2] with the same content give the same answer
    k = pred.shape[1]
    per = np.repeat(others[:, None], k, axis=1)
    np.testing.assert_array_equal(np.asarray(col.collisions(pred, per, np.repeat(mask[:, None], k, 1))), got32)


def test_col_pred_pairs_match_the_reimplementation_and_pair_sample_j_with_j():
    rng = np.random.default_rng(RNG_SEED + 2)
    b, k, p = 11, 3, 6
    window_id = rng.integers(0, 4, b)
    window_id[-1] = 99  # a window with one agent: never collides
    pred = rng.uniform(-0.6, 0.6, (b, 1, 1, 2)) + np.cumsum(rng.normal(0, 0.1, (b, k, p, 2)), axis=2)
    want = ref_col_pred(window_id, pred)
    assert 0.1 < want.mean() < 0.95
    np.testing.assert_array_equal(np.asarray(col.col_pred_pairs(window_id, pred)), want)
    assert not np.asarray(col.col_pred_pairs(window_id, pred))[-1].any()
    # pairing: A's sample 1 overlaps B's sample 0 only, which is not its partner
    line = np.stack([np.linspace(0, 3, p), np.zeros(p)], -1)
    two = np.zeros((2, 2, p, 2))
    two[0, 0], two[0, 1] = line, line + [0, 5.0]
    two[1, 0], two[1, 1] = line + [0, 5.0], line + [0, 9.0]
    got = np.asarray(col.col_pred_pairs(np.array([7, 7]), two))
    np.testing.assert_array_equal(got, [[False, False], [False, False]])
    two[1, 1] = line + [0, 5.1]  # now sample 1 of both agents overlap
    np.testing.assert_array_equal(np.asarray(col.col_pred_pairs(np.array([7, 7]), two)), [[False, True], [False, True]])


def test_window_pairs_lists_every_pair_of_a_window_once():
    a, b = col.window_pairs(np.array([5, 2, 5, 5, 9, 2]))
    assert sorted(zip(a.tolist(), b.tolist())) == [(0, 2), (0, 3), (1, 5), (2, 3)]
    a, b = col.window_pairs(np.array([1, 2, 3]))
    assert a.shape == b.shape == (0,)
    wid = np.random.default_rng(RNG_SEED).integers(0, 6, 40)
    a, b = col.window_pairs(wid)
    want = {(i, j) for i in range(40) for j in range(i + 1, 40) if wid[i] == wid[j]}
    assert len(a) == len(want) and {tuple(sorted(x)) for x in zip(a.tolist(), b.tolist())} == want
    # the padded-pair path of scoring equals the reference: extra pairs (0, 0) marked invalid
    pred = np.cumsum(np.random.default_rng(RNG_SEED + 5).normal(0, 0.15, (40, 2, 6, 2)), axis=2)
    pad = 256 - len(a)
    got = col.pair_collisions(pred, np.r_[a, np.zeros(pad, int)], np.r_[b, np.zeros(pad, int)],
                              np.r_[np.ones(len(a), bool), np.zeros(pad, bool)])
    want = ref_col_pred(wid, pred)
    assert 0.05 < want.mean() < 0.95
    np.testing.assert_array_equal(np.asarray(got), want)


# --------------------------------------------------------------------------- types

F, P = 8, 12


def _agent(kind):
    """obs [F, 2], fut [P, 2] for 'static', 'linear' and 'arc' (a 4 m radius turn)."""
    if kind == "static":
        path = np.stack([np.linspace(0, 0.6, F + P), np.zeros(F + P)], -1)
    elif kind == "linear":
        path = np.stack([0.48 * np.arange(F + P), np.zeros(F + P)], -1)
    else:
        path = arc(F + P)
    return path[:F], path[F:]


def _ahead(path, dist_m, bearing_deg=0.0, stride=3):
    """A neighbour at dist_m from path[t] at bearing_deg to the stride-3 heading, every frame."""
    out = np.empty_like(path)
    for t in range(len(path)):
        v = path[t] - path[max(t - stride, 0)] if t > 0 else path[1] - path[0]
        h = math.atan2(v[1], v[0]) + math.radians(bearing_deg)
        out[t] = path[t] + dist_m * np.array([math.cos(h), math.sin(h)])
    return out


def _types_batch():
    """One row per hand case: (obs, fut, nbr [K, F + P, 2], nbr mask [K, F + P], expected type)."""
    cases = []

    def add(kind, nbrs, masks, want):
        obs, fut = _agent(kind)
        cases.append((obs, fut, nbrs, masks, want))

    path_arc = np.concatenate(_agent("arc"))
    path_lin = np.concatenate(_agent("linear"))
    path_sta = np.concatenate(_agent("static"))
    full = np.ones((1, F + P), bool)
    add("static", _ahead(path_sta, 2.0)[None], full, 1)  # static wins over a neighbour ahead
    add("linear", _ahead(path_lin, 2.0)[None], full, 2)  # linear wins over a neighbour ahead
    add("arc", _ahead(path_arc, 3.0)[None], full, 3)  # in the cone
    add("arc", _ahead(path_arc, 3.0, 10.0)[None], full, 3)  # 10 degrees off: still in +-15
    add("arc", _ahead(path_arc, 3.0, 20.0)[None], full, 4)  # 20 degrees off: outside
    add("arc", _ahead(path_arc, 5.5)[None], full, 4)  # ahead but beyond 5 m
    add("arc", _ahead(path_arc, 3.0, 180.0)[None], full, 4)  # behind
    obs_only = full.copy()
    obs_only[:, F:] = False
    add("arc", _ahead(path_arc, 3.0)[None], obs_only, 4)  # ahead only while observed
    one = np.zeros_like(full)
    one[0, F + 6] = True
    add("arc", _ahead(path_arc, 3.0)[None], one, 3)  # a single future frame is enough
    add("arc", np.full((1, F + P, 2), np.nan), np.zeros_like(full), 4)  # neighbour never present
    beside = arc(F + P, radius=4.6, step=0.48 * 4.6 / 4.0)  # abreast, 0.6 m outside: a group, never in the cone
    add("arc", beside[None], full, 3)
    gap = full.copy()
    gap[0, 2] = False
    add("arc", beside[None], gap, 4)  # a group needs the whole window
    add("linear", np.full((1, F + P, 2), 1e3), full, 2)
    return cases


def _stack(cases):
    obs = np.stack([c[0] for c in cases])
    fut = np.stack([c[1] for c in cases])
    nbr = np.stack([c[2] for c in cases])
    m = np.stack([c[3] for c in cases])
    want = np.array([c[4] for c in cases])
    return obs, fut, nbr[:, :, :F], m[:, :, :F], nbr[:, :, F:], m[:, :, F:], want


def test_trajectory_type_hand_cases():
    *args, want = _stack(_types_batch())
    got = np.asarray(cat.trajectory_type(*args))
    np.testing.assert_array_equal(got, want)
    assert got.dtype == np.int32
    # without the group rule the concentric walker is non-linear
    no_grp = np.asarray(cat.trajectory_type(*args, groups=False))
    assert no_grp[10] == 4 and np.array_equal(np.delete(no_grp, 10), np.delete(want, 10))
    assert cat.TYPE_NAMES == {1: "static", 2: "linear", 3: "interacting", 4: "non-linear"}
    # no neighbours at all
    obs, fut = args[0], args[1]
    empty = np.zeros((len(obs), 0, F, 2)), np.zeros((len(obs), 0, F), bool)
    emptyf = np.zeros((len(obs), 0, P, 2)), np.zeros((len(obs), 0, P), bool)
    got0 = np.asarray(cat.trajectory_type(obs, fut, *empty, *emptyf))
    np.testing.assert_array_equal(got0, np.where(want == 3, 4, want))


def test_type_flags_match_the_trajnet_reimplementation_on_random_scenes():
    rng = np.random.default_rng(RNG_SEED)
    b, kk, f, p = 64, 4, 8, 6
    heading = rng.uniform(-math.pi, math.pi, b)
    speed = rng.uniform(0.0, 0.7, b)
    turn = rng.normal(0, 0.25, b)
    ang = heading[:, None] + turn[:, None] * np.arange(f + p)
    path = np.cumsum(speed[:, None, None] * np.stack([np.cos(ang), np.sin(ang)], -1), axis=1)
    nbr = path[:, None] + rng.uniform(-6, 6, (b, kk, 1, 2)) + np.cumsum(rng.normal(0, 0.2, (b, kk, f + p, 2)), 2)
    m = rng.uniform(size=(b, kk, f + p)) < 0.7
    nbr[~m] = np.nan
    obs, fut = path[:, :f], path[:, f:]
    args = (obs, fut, nbr[:, :, :f], m[:, :, :f], nbr[:, :, f:], m[:, :, f:])
    with jax.enable_x64(True):
        flags = [np.asarray(x) for x in cat._type_flags(
            *(np.nan_to_num(a) if a.dtype != bool else a for a in args),
            1.0, 1.0, 5.0, 15.0, 0.8, 0.2, stride=3)]
        types = np.asarray(cat.trajectory_type(*args))
    want = np.array([ref_type_flags(*(a[i] for a in args)) for i in range(b)])  # [B, 4]
    np.testing.assert_array_equal(np.stack(flags, -1), want)
    assert want[:, 2].any() and not want[:, 2].all() and want[:, 1].any()
    static, linear, cone, group = want.T
    expect = np.where(static, 1, np.where(linear, 2, np.where(cone | group, 3, 4)))
    np.testing.assert_array_equal(types, expect)


# --------------------------------------------------------------------------- generic


def test_zero_samples_or_steps_raise_a_one_line_data_error():
    z = np.zeros
    bad = [
        lambda: dist.min_of_k(z((2, 0, 3, 2)), z((2, 3, 2))),
        lambda: dist.min_of_k(z((2, 4, 0, 2)), z((2, 0, 2))),
        lambda: dist.min_of_k(z((2, 4, 3, 2)), z((2, 4, 2))),
        lambda: dist.kde_nll(z((2, 0, 3, 2)), z((2, 3, 2))),
        lambda: dist.kde_nll(z((2, 4, 0, 2)), z((2, 0, 2))),
        lambda: col.collisions(z((2, 0, 3, 2)), z((2, 1, 3, 2)), z((2, 1, 3), bool)),
        lambda: col.collisions(z((2, 1, 0, 2)), z((2, 1, 0, 2)), z((2, 1, 0), bool)),
        lambda: col.collisions(z((2, 1, 3, 2)), z((2, 1, 4, 2)), z((2, 1, 4), bool)),
        lambda: col.col_pred_pairs(np.arange(3), z((2, 1, 3, 2))),
        lambda: cat.trajectory_type(z((2, 8, 2)), z((2, 0, 2)), z((2, 1, 8, 2)), z((2, 1, 8), bool),
                                     z((2, 1, 0, 2)), z((2, 1, 0), bool)),
        lambda: cat.trajectory_type(z((2, 1, 2)), z((2, 3, 2)), z((2, 1, 1, 2)), z((2, 1, 1), bool),
                                     z((2, 1, 3, 2)), z((2, 1, 3), bool)),
    ]
    for f in bad:
        with pytest.raises(DataError) as err:
            f()
        assert "\n" not in str(err.value) and str(err.value)


def test_jit_equals_no_jit():
    """The float kernels give the same numbers op by op. (trajectory_type is integer-valued
    and checked against the NumPy reference instead: its eager run costs seconds of
    per-primitive compilation.)"""
    rng = np.random.default_rng(RNG_SEED + 3)
    pred, others, mask = random_scene(rng, b=6)
    samples, truth = _kde_case(rng, b=3)

    def run():
        return (dist.min_of_k(pred, others[:, 0]), dist.kde_nll(samples, truth),
                col.collisions(pred, others, mask))

    jitted = jax.tree.map(np.asarray, run())
    with jax.disable_jit():
        eager = jax.tree.map(np.asarray, run())
    for a, e in zip(jax.tree.leaves(jitted), jax.tree.leaves(eager)):
        np.testing.assert_allclose(a, e, rtol=1e-5, atol=1e-6)
    assert jitted[2].any() and not jitted[2].all()


def test_rows_are_independent():
    """Each row's answer is the same alone as in a batch whose other rows have other masks."""
    rng = np.random.default_rng(RNG_SEED + 4)
    pred, others, mask = random_scene(rng, b=5)
    whole = np.asarray(col.collisions(pred, others, mask))
    samples, truth = _kde_case(rng, b=3)
    nll = np.asarray(dist.kde_nll(samples, truth))
    *targs, _ = _stack(_types_batch())
    types = np.asarray(cat.trajectory_type(*targs))
    for i in range(5):
        np.testing.assert_array_equal(np.asarray(col.collisions(pred[i:i + 1], others[i:i + 1], mask[i:i + 1]))[0], whole[i])
    for i in range(3):
        np.testing.assert_allclose(np.asarray(dist.kde_nll(samples[i:i + 1], truth[i:i + 1]))[0], nll[i], rtol=1e-6)
    for i in range(len(types)):
        assert int(cat.trajectory_type(*(a[i:i + 1] for a in targs))[0]) == types[i]


def test_edge_cases_raise_no_nan_under_debug_nans():
    """Inputs are NaN-free here (debug_nans would flag a NaN input itself); garbage sits
    behind the masks instead. NaN behind a mask is covered by the hand cases."""
    rng = np.random.default_rng(RNG_SEED + 5)
    b, k, kk, p = 3, 1, 2, 5
    pred = rng.normal(size=(b, k, p, 2))
    others = np.full((b, kk, p, 2), 1e30)  # all masked
    none = np.zeros((b, kk, p), bool)
    obs = np.zeros((b, 4, 2))
    fut = np.zeros((b, p, 2))  # standing agents
    with jax.debug_nans(True):
        assert not np.asarray(col.collisions(pred, others, none)).any()
        assert not np.asarray(col.collisions(pred, np.zeros((b, 0, p, 2)), np.zeros((b, 0, p), bool))).any()
        assert not np.asarray(col.collisions(pred[:, :, :1], pred[:, :, :1], np.ones((b, 1, 1), bool))).any()
        assert not np.asarray(col.col_pred_pairs(np.arange(b), pred)).any()
        ade, fde = dist.min_of_k(pred, pred[:, 0])
        assert np.all(np.asarray(ade) == 0) and np.all(np.asarray(fde) == 0)
        for s in (np.zeros((b, 1, p, 2)), np.zeros((b, 7, p, 2)), pred[:, :1], pred[:, :, :1] * [1, 0]):
            assert np.all(np.isfinite(np.asarray(dist.kde_nll(s, fut[:, :s.shape[2]]))))
        t = cat.trajectory_type(obs, fut, np.full((b, kk, 4, 2), 1e30), np.zeros((b, kk, 4), bool),
                                 others, none)
        np.testing.assert_array_equal(np.asarray(t), [1, 1, 1])
        t = cat.trajectory_type(obs, fut, np.zeros((b, 0, 4, 2)), np.zeros((b, 0, 4), bool),
                                 np.zeros((b, 0, p, 2)), np.zeros((b, 0, p), bool))
        np.testing.assert_array_equal(np.asarray(t), [1, 1, 1])
