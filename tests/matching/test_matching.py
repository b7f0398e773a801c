"""Database, similarity Res, exact and fast (representative-tree) top-k matching."""
from __future__ import annotations

import numpy as np
import pytest

from pfmap_jax import matching
from pfmap_jax.data import database
from pfmap_jax.data.readers import data_root, read_trajectories
from pfmap_jax.data.windows import WindowConfig, windows_from_frame
from pfmap_jax.matching import similarity
from pfmap_jax.matching.candidates import candidates, matcher_for, sim_weights

K3 = 3


def _clustered(n, d, seed, n_clusters=6, spread=3.0):
    """Descriptors in a few Gaussian clusters (continuous values: no ties)."""
    rng = np.random.default_rng(seed)
    centres = rng.normal(0.0, spread * 3, (n_clusters, d))
    lab = rng.integers(0, n_clusters, n)
    return (centres[lab] + rng.normal(0.0, spread, (n, d))).astype(np.float32)


def _ref_topk(q, a, k):
    """Independent NumPy float64 reference: indices [B, k] and Res [B, k]."""
    d = np.sqrt(((q[:, None, :].astype(np.float64) - a[None].astype(np.float64)) ** 2).sum(-1))
    idx = np.argsort(d, axis=1, kind="stable")[:, :k]
    return idx, np.take_along_axis(d, idx, axis=1)


@pytest.fixture(scope="module")
def synth():
    db = _clustered(700, 12, seed=0)
    q = _clustered(150, 12, seed=1)
    return db, q, matching.build_matcher(db, n_reps=9)


# ----------------------------------------------------------------------------- matching


def test_chunked_exact_equals_numpy_reference(synth):
    db, q, m = synth
    ref_i, ref_r = _ref_topk(q, db, 5)
    # chunks that divide neither N = 700 nor B = 150
    r = matching.match(m, q, 5, "exact", db_chunk=64, query_chunk=37)
    np.testing.assert_array_equal(r.idx, ref_i)
    np.testing.assert_allclose(r.res, ref_r, rtol=1e-5, atol=1e-4)
    assert (r.scored == 700).all() and not r.overflow.any()
    # chunk size must not change the answer
    r2 = matching.match(m, q, 5, "exact", db_chunk=700, query_chunk=150)
    np.testing.assert_array_equal(r2.idx, r.idx)


def test_unbounded_window_is_brute_force(synth):
    db, q, m = synth
    ref_i, ref_r = _ref_topk(q, db, K3)
    r = matching.match(m, q, K3, "fast", delta=np.inf, capacity=None, slot_chunk=96, query_chunk=40)
    np.testing.assert_array_equal(r.idx, ref_i)
    np.testing.assert_allclose(r.res, ref_r, rtol=1e-5, atol=1e-4)
    assert (r.scored == 700).all()  # every structure scored exactly once (reps + groups)
    assert not r.overflow.any()


def test_fast_path_scores_fewer_and_is_exact_within_delta(synth):
    """Res is a metric, so every structure within delta of the query is in a window:
    where the k-th best Res <= delta the fast path must return the exact top-k."""
    db, q, m = synth
    ref_i, ref_r = _ref_topk(q, db, K3)
    delta = float(np.quantile(ref_r[:, -1], 0.6))
    r = matching.match(m, q, K3, "fast", delta=delta)
    assert r.scored.mean() < 700 * 0.9  # the windows do prune
    sure = ref_r[:, -1] <= delta * (1 - 1e-4)
    assert sure.sum() > 50
    np.testing.assert_array_equal(r.idx[sure], ref_i[sure])
    # anything returned is a real structure with its true Res
    ok = r.idx >= 0
    true = np.sqrt(((q[:, None] - db[np.maximum(r.idx, 0)]) ** 2).sum(-1))
    np.testing.assert_allclose(r.res[ok], true[ok], rtol=1e-5, atol=1e-4)


def test_result_does_not_depend_on_database_order(synth):
    db, q, m = synth
    perm = np.random.default_rng(5).permutation(len(db))
    mp = matching.build_matcher(db[perm], n_reps=9)
    np.testing.assert_array_equal(np.sort(perm[np.asarray(mp.rep_idx)]), np.sort(np.asarray(m.rep_idx)))
    for kw in (dict(mode="fast", delta=4.0), dict(mode="fast", delta=np.inf), dict(mode="exact")):
        a = matching.match(m, q, K3, **kw)
        b = matching.match(mp, q, K3, **kw)
        np.testing.assert_array_equal(perm[b.idx], a.idx)
        np.testing.assert_allclose(b.res, a.res, rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(b.scored, a.scored)


def test_query_equal_to_a_structure_finds_it_first(synth):
    db, _, m = synth
    pick = np.array([0, 3, 77, 250, 699] + list(np.asarray(m.rep_idx[:3])))
    for mode in ("fast", "exact"):
        r = matching.match(m, db[pick], K3, mode, delta=2.0)
        np.testing.assert_array_equal(r.idx[:, 0], pick)
        assert np.all(r.res[:, 0] < 1e-5)
        assert np.all(r.res[:, 1] > 1e-3)


def test_capacity_truncates_and_flags_overflow(synth):
    db, q, m = synth
    full = matching.match(m, q, K3, "fast", delta=np.inf)
    cap = 100
    r = matching.match(m, q, K3, "fast", delta=np.inf, capacity=cap, slot_chunk=32)
    assert r.overflow.all()  # 700 - 9 members never fit in 100 slots
    assert (r.scored == m.n_reps + cap).all()
    assert (r.in_window == full.scored).all()
    roomy = matching.match(m, q, K3, "fast", delta=1.0, capacity=len(db))
    assert not roomy.overflow.any()
    # truncated results are still valid structures, sorted, and never better than exact
    assert (np.diff(r.res, axis=1) >= 0).all()
    assert (r.res[:, 0] >= full.res[:, 0] - 1e-5).all()


def test_fewer_structures_than_k_are_masked():
    db = _clustered(4, 5, seed=3)
    m = matching.build_matcher(db, n_reps=28)  # clamped to N
    assert m.n_reps == 4
    for mode in ("fast", "exact"):
        r = matching.match(m, db[:2], 6, mode)
        assert (r.idx[:, 4:] == -1).all() and np.isinf(r.res[:, 4:]).all()
        assert sorted(r.idx[0, :4]) == [0, 1, 2, 3]


# ----------------------------------------------------------------------------- Res formula


def _walker(step, f=8):
    """Straight walker along +x at ``step`` metres per step, agent frame."""
    return np.stack([np.arange(-(f - 1), 1) * step, np.zeros(f)], axis=-1)


def _desc(obs_list, nbr_list=None, K=2):
    f = 8
    B = len(obs_list)
    nbr = np.zeros((B, K, f, 2), np.float32)
    mask = np.zeros((B, K, f), bool)
    for b, ns in enumerate(nbr_list or [[]] * B):
        for j, n in enumerate(ns):
            nbr[b, j] = n
            mask[b, j] = True
    return np.asarray(similarity.descriptors(np.stack(obs_list), nbr, mask))


def test_res_hand_values():
    # two straight walkers, 0.5 and 0.4 m per step: the history points differ by 0.1 t m
    # (t = 1..7), RMS 0.1 sqrt(140 / 7) m = 0.4472 m = 4.472 Res (decimetres)
    d = _desc([_walker(0.5), _walker(0.4)])
    assert d.shape == (2, similarity.descriptor_dim(8))
    r = float(similarity.res_direct(d[0], d[1]))
    assert r == pytest.approx(np.sqrt(20.0), rel=1e-5)
    assert float(similarity.res_matrix(d[:1], d[1:])[0, 0]) == pytest.approx(r, rel=1e-4)
    # a standing neighbour 1 m ahead of a 1.25 m/s walker: Imp = exp(-0.25 v d^2 - 0.5 d^2 / v)
    # and the block is Imp * (1, 0, 0, 0) scaled by 10 / sqrt(7)
    ahead = np.tile([1.0, 0.0], (8, 1))
    d2 = _desc([_walker(0.5), _walker(0.5)], [[ahead], []])
    imp = np.exp(-0.25 * 1.25 - 0.5 / 1.25)
    assert float(similarity.res_direct(d2[0], d2[1])) == pytest.approx(10 / np.sqrt(7) * imp, rel=1e-5)
    # the same neighbour 1 m behind weighs less (behind lobe exp(-v d^2))
    behind = np.tile([-1.0, 0.0], (8, 1))
    d3 = _desc([_walker(0.5), _walker(0.5)], [[behind], []])
    imp_b = np.exp(-0.25 * 1.25 - 1.25)
    assert float(similarity.res_direct(d3[0], d3[1])) == pytest.approx(10 / np.sqrt(7) * imp_b, rel=1e-5)
    # a moving neighbour adds tau * velocity (m/s) into the block
    moving = np.stack([np.full(8, 1.0), np.arange(8) * 0.2], axis=-1)  # 0.5 m/s along +y
    d4 = _desc([_walker(0.5), _walker(0.5)], [[moving], [ahead]])
    dist = np.hypot(1.0, 1.4)
    imp_m = np.exp(-0.25 * 1.25 * dist**2 - 0.5 * dist**2 / 1.25)
    blk = imp_m * np.array([1.0, 1.4, 0.0, 0.5]) - imp * np.array([1.0, 0.0, 0.0, 0.0])
    assert float(similarity.res_direct(d4[0], d4[1])) == pytest.approx(10 / np.sqrt(7) * np.linalg.norm(blk), rel=1e-5)


def test_neighbour_order_does_not_matter():
    rng = np.random.default_rng(2)
    f, K = 8, 6
    obs = _walker(0.45)[None]
    nbr = rng.normal(0, 1.5, (1, K, f, 2)).astype(np.float32)
    mask = rng.random((1, K, f)) < 0.8
    mask[:, :, -1] = True
    perm = rng.permutation(K)
    a = similarity.descriptors(obs, nbr, mask)
    b = similarity.descriptors(obs, nbr[:, perm], mask[:, perm])
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-6)


def test_only_the_most_influential_neighbours_count():
    """J = 4 neighbours 1-1.5 m from the agent, and a fifth 3 m away (less influential, not
    negligible: its block moves the descriptor by 0.015 Res, 1e4 times the tolerance): with the
    J near ones the far one changes nothing, wherever it sits in the list; with only J - 1 near
    ones it counts."""
    J = similarity.DescriptorConfig().n_neighbours
    assert J == 4
    f = 8
    obs = _walker(0.45)[None]
    near = np.array([[1.0, 0.3], [0.2, -1.2], [-0.8, 1.0], [1.1, -0.9]])  # offsets at every step

    def desc(offsets):
        nbr = (obs[0][None] + np.asarray(offsets)[:, None, :])[None].astype(np.float32)  # [1, n, f, 2]
        return np.asarray(similarity.descriptors(obs, nbr, np.ones(nbr.shape[:3], bool)))[0]

    far = [3.0, 0.5]
    base = desc(near)
    for at in range(J + 1):
        np.testing.assert_allclose(desc(np.insert(near, at, far, axis=0)), base, atol=1e-6, err_msg=str(at))
    assert np.linalg.norm(desc(np.insert(near[1:], 0, far, axis=0)) - desc(near[1:])) > 0.01


def test_matrix_product_equals_direct():
    a = _clustered(50, 9, seed=7)
    q = _clustered(20, 9, seed=8)
    np.testing.assert_allclose(
        np.asarray(similarity.res_matrix(q, a)), np.asarray(similarity.res_direct(q[:, None], a[None])),
        rtol=1e-4, atol=1e-3,
    )


# ----------------------------------------------------------------------------- real data

SMALL = data_root() / "val" / "crowds_zara01_val.txt"


@pytest.fixture(scope="module")
def real():
    cfg = WindowConfig(pred_len=8)
    df = read_trajectories(SMALL)
    return cfg, df, windows_from_frame(df, cfg, name="zara01")


def test_similarity_invariant_to_rotating_and_translating_a_scene(real):
    cfg, df, b = real
    th = 0.9
    rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    moved = df.copy()
    moved[["x", "y"]] = df[["x", "y"]].to_numpy() @ rot.T + np.array([123.4, -56.7])
    b2 = windows_from_frame(moved, cfg, name="zara01")
    assert b2.size == b.size > 50
    np.testing.assert_array_equal(b2.agent_id, b.agent_id)
    moving = np.linalg.norm(b.obs[:, -1] - b.obs[:, 0], axis=-1) > 1e-3
    assert moving.sum() > 50
    d1 = np.asarray(similarity.batch_descriptors(b))[moving]
    d2 = np.asarray(similarity.batch_descriptors(b2))[moving]
    np.testing.assert_allclose(d2, d1, atol=2e-3)
    np.testing.assert_allclose(
        np.asarray(similarity.res_matrix(d2[:40], d2)), np.asarray(similarity.res_matrix(d1[:40], d1)), atol=1e-2
    )
    # and the descriptors are not trivially constant: the scene has real variety
    assert np.asarray(similarity.res_matrix(d1[:40], d1)).max() > 5.0


def test_candidates_of_database_members_are_their_own_futures(real):
    cfg, _, b = real
    db = database.from_batch(b)
    assert db.descriptor.shape == (b.size, similarity.descriptor_dim(cfg.obs_len))
    m = matcher_for(db)
    assert matcher_for(db) is m  # cached
    pick = np.arange(0, b.size, max(1, b.size // 25))
    # a structure's twin (same window, other agent) can only tie, never beat Res 0
    fut, mask, res, scored = candidates(b.take(pick), db, m, K3)
    assert fut.shape == (len(pick), K3, cfg.pred_len, 2) and mask.all()
    assert np.all(res[:, 0] < 1e-3)
    np.testing.assert_allclose(fut[:, 0], b.fut[pick], atol=1e-5)
    assert np.all((scored >= m.n_reps) & (scored <= db.size))
    w = sim_weights(res, mask)
    np.testing.assert_allclose(w.sum(1), 1.0)
    assert np.all(w[:, 0] >= w[:, 1])


def test_a_batch_is_matched_once_per_match_asked_and_equals_a_fresh_match(real, monkeypatch):
    from pfmap_jax.matching import candidates as cmod
    from pfmap_jax.matching.index import match

    cfg, _, b = real
    db = database.from_batch(b)  # the shapes of the test above: its kernels are compiled already
    m = matcher_for(db)
    q = b.take(np.arange(0, b.size, max(1, b.size // 25)))
    runs = []
    monkeypatch.setattr(cmod, "match", lambda *a, **kw: runs.append(a[2:]) or match(*a, **kw))
    first = candidates(q, db, m, K3, residual=True)  # pfmap's call (residual futures)
    again = candidates(q, db, m, K3)  # Sim-k's: the same match
    assert len(runs) == 1
    one = candidates(q, db, m, 1)  # another k: another match
    assert len(runs) == 2 and one[0].shape[1] == 1
    twin = q.take(np.arange(q.size))  # equal arrays, other objects: never a hit
    fresh = candidates(twin, db, m, K3)
    assert len(runs) == 3
    for x, y in zip(again, fresh):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(first[1], fresh[1])
    r = match(m, similarity.batch_descriptors(q), K3, "fast")
    np.testing.assert_array_equal(again[2], r.res)


def test_build_database_uses_training_split_only():
    files = database.database_files("zara1")
    names = [f.name for f in files]
    assert all(f.parent.name == "train" for f in files)
    assert "crowds_zara01_train.txt" not in names and "crowds_zara02_train.txt" in names
    allf = database.database_files(None)
    assert len(allf) == len(list((data_root() / "train").glob("*.txt"))) and len(allf) > len(files)
