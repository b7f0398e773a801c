"""The matching modes against each other: ``exact_pruned`` returns brute force's idx and res
bit for bit (ties by the same rule); ``fast`` on slabs returns the gathered-slot kernel's
answer (the range search before the slab layout) bit for bit, and its recall against brute
force is measured; ``fast_slab`` (no replays) equals ``fast`` wherever its certificate held."""
from __future__ import annotations

import numpy as np
import pytest

from pfmap_jax import matching
from pfmap_jax.data.database import build_database
from pfmap_jax.data.readers import SCENES
from pfmap_jax.data.windows import WindowConfig, scene_batch
from pfmap_jax.matching import matcher_for, similarity

K = 3


def _recall(a, b):
    return float(np.mean([len(set(x) & set(y)) / len(y) for x, y in zip(a, b)]))


def _assert_same(r, ref):
    np.testing.assert_array_equal(r.idx, ref.idx)
    np.testing.assert_array_equal(r.res, ref.res)


def _scene(scene, horizon, n=None):
    w = WindowConfig(pred_len=horizon)
    m = matcher_for(build_database(scene, w))
    q = np.asarray(similarity.batch_descriptors(scene_batch(scene, "test", w)), np.float32)
    return m, (q if n is None else q[np.random.default_rng(0).permutation(len(q))[:n]])


@pytest.fixture(scope="module")
def hotel():
    """The hotel database of the golden tests (shared in-process) and 600 of its test queries."""
    return _scene("hotel", 8, 600)


def test_exact_pruned_equals_brute_force_on_a_real_database(hotel):
    m, q = hotel
    ex = matching.match(m, q, K, "exact")
    pr = matching.match(m, q, K, "exact_pruned")
    _assert_same(pr, ex)
    assert pr.scored.mean() < 0.9 * m.size  # it does prune
    assert pr.replayed.mean() < 0.2  # and proves most answers itself


@pytest.mark.slow
def test_exact_pruned_other_k_and_chunks(hotel):
    m, q = hotel
    _assert_same(matching.match(m, q[:77], 5, "exact_pruned", query_chunk=40), matching.match(m, q[:77], 5, "exact", query_chunk=40))


def test_fast_slabs_equal_the_gathered_range_search_and_recall(hotel):
    m, q = hotel
    q = q[:256]  # the gathered kernel is slow
    ex = matching.match(m, q, K, "exact")
    for delta in (2.0,):
        slab = matching.match(m, q, K, "fast", delta=delta)
        gather = matching.match(m, q, K, "fast", delta=delta, capacity=m.size)  # the old kernel
        _assert_same(slab, gather)
        np.testing.assert_array_equal(slab.scored, gather.scored)
        # exact wherever the k-th best Res lies within delta (Res is a metric)
        sure = ex.res[:, -1] <= delta * (1 - 1e-4)
        assert sure.sum() > 20
        np.testing.assert_array_equal(slab.idx[sure], ex.idx[sure])
    # the paper's delta = 2: most of the top-3 found, a fraction of the database scored
    rec = _recall(slab.idx, ex.idx)
    assert 0.8 < rec < 1.0, rec
    assert slab.scored.mean() < 0.5 * m.size
    # fast_slab: fast's first try alone; where that try was certified, the same answer
    alone = matching.match(m, q, K, "fast_slab", delta=2.0)
    sure = ~slab.replayed
    assert sure.mean() > 0.8 and not alone.replayed.any()
    np.testing.assert_array_equal(alone.idx[sure], slab.idx[sure])
    np.testing.assert_array_equal(alone.res[sure], slab.res[sure])
    assert _recall(alone.idx, ex.idx) > rec - 0.02


def _ties(seed):
    """A database with exact duplicates and lattice points (many equal distances)."""
    rng = np.random.default_rng(seed)
    base = rng.integers(-3, 4, (300, 6)).astype(np.float32)  # lattice: ties everywhere
    dup = base[rng.integers(0, 300, 100)]
    cont = rng.normal(0, 2, (200, 6)).astype(np.float32)
    db = np.concatenate([base, dup, cont])[rng.permutation(600)]
    q = np.concatenate([db[rng.integers(0, 600, 40)], rng.integers(-3, 4, (40, 6)).astype(np.float32),
                        rng.normal(0, 2, (40, 6)).astype(np.float32)])
    return db, q


def test_exact_pruned_equals_brute_force_with_ties_and_duplicates():
    db, q = _ties(0)
    m = matching.build_matcher(db, n_reps=7)
    _assert_same(matching.match(m, q, K, "exact_pruned"), matching.match(m, q, K, "exact"))


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_exact_pruned_and_slabs_with_ties_other_k_and_chunks(seed):
    db, q = _ties(seed)
    m = matching.build_matcher(db, n_reps=7 + seed)
    for k in (1, 3, 8):
        ex = matching.match(m, q, k, "exact", query_chunk=32)
        pr = matching.match(m, q, k, "exact_pruned", query_chunk=32)
        _assert_same(pr, ex)
    # the slab kernel agrees with the gathered one there too
    _assert_same(matching.match(m, q, K, "fast", delta=2.0, query_chunk=32),
                 matching.match(m, q, K, "fast", delta=2.0, query_chunk=32, capacity=len(db)))


@pytest.mark.slow
@pytest.mark.parametrize("n", [1, 2, 5, 40])
def test_exact_pruned_on_tiny_databases(n):
    """Fewer structures than k, all of them representatives, a single group."""
    rng = np.random.default_rng(n)
    db = rng.normal(0, 1, (n, 4)).astype(np.float32)
    m = matching.build_matcher(db, n_reps=28)
    q = rng.normal(0, 1, (9, 4)).astype(np.float32)
    _assert_same(matching.match(m, q, 4, "exact_pruned"), matching.match(m, q, 4, "exact"))


@pytest.mark.slow
@pytest.mark.parametrize("scene", SCENES)
@pytest.mark.parametrize("horizon", [8, 12])
def test_exact_pruned_and_slabs_on_every_scene(scene, horizon):
    m, q = _scene(scene, horizon)
    ex = matching.match(m, q, K, "exact")
    _assert_same(matching.match(m, q, K, "exact_pruned"), ex)
    _assert_same(matching.match(m, q, K, "fast"), matching.match(m, q, K, "fast", capacity=m.size))


def test_threaded_chunks_give_the_one_thread_answer(hotel, monkeypatch):
    """``index._run`` issues its query chunks from one thread per CPU; with one thread
    (``run_split`` forced to workers=1) every mode returns the same arrays."""
    from pfmap_jax import threads
    from pfmap_jax.matching import index

    m, q = hotel
    q = q[:300]  # three chunks of 128 (the last padded)
    calls = []

    def counting(items, work, workers=None):
        calls.append(len(items))
        return threads.run_split(items, work, 2)

    monkeypatch.setattr(index, "run_split", counting)
    two = {mode: matching.match(m, q, K, mode) for mode in ("exact", "fast", "exact_pruned")}
    assert calls and max(calls) == 3
    monkeypatch.setattr(index, "run_split", lambda items, work, workers=None: threads.run_split(items, work, 1))
    for mode, r in two.items():
        one = matching.match(m, q, K, mode)
        _assert_same(r, one)
        np.testing.assert_array_equal(r.scored, one.scored)
        np.testing.assert_array_equal(r.replayed, one.replayed)


def test_kernel_executables_from_disk_give_the_same_answers(hotel, tmp_path, monkeypatch):
    """With ``pfmap_jax.executables`` on (what the CLI runs), the matching kernels are compiled ahead of
    time, written, and read back by a fresh wrapper (a new process's view): the same arrays as
    plain ``jax.jit``."""
    from pfmap_jax import executables
    from pfmap_jax.matching import brute, ranges

    m, q = hotel
    q = q[:200]
    plain = {mode: matching.match(m, q, K, mode) for mode in ("exact", "fast")}
    executables.enable(tmp_path)
    try:
        for round_ in ("compiled", "loaded"):
            if round_ == "loaded":  # fresh wrappers: nothing in memory, every executable read from disk
                for mod, name in ((ranges, "slab_kernel"), (ranges, "gather_kernel"), (brute, "exact_kernel")):
                    monkeypatch.setattr(mod, name, executables.CachedJit(getattr(mod, name)._fn, getattr(mod, name)._static))
            for mode, ref in plain.items():
                got = matching.match(m, q, K, mode)
                _assert_same(got, ref)
                np.testing.assert_array_equal(got.scored, ref.scored)
        assert any(p.name.startswith("slab_kernel-") for p in tmp_path.iterdir())
    finally:
        executables.disable()
