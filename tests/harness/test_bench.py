"""``pfmap bench`` end to end on a tiny batch: every stage runs, the references agree, the
report renders. A check that the harness works, not a timing (no figure is asserted)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pfmap_jax.harness import bench, bench_matching, bench_report
from pfmap_jax.matching import build_matcher, match


def test_bench_batch_runs_every_stage_and_checks_the_references(hotel8, hotel8_pfmap):
    _, queries = hotel8
    model = hotel8_pfmap  # the pfmap model of the golden and leakage tests (database and compilation shared)
    cfg = bench.BenchConfig(batches=(8,), scene="hotel", horizon=8, numpy_sample=2, scipy_sample=2,
                            workers=2, scipy_procs=False, repeats=1)
    row = bench.bench_batch(model, bench.tile_batch(queries, 8), cfg)
    assert row["batch"] == 8
    assert row["relaxation"]["bitwise_equal_plain_loop"]
    assert row["relaxation_threads"]["bitwise_equal_single_call"]
    assert row["scipy"]["max_rel_err"] <= bench.REL_TOL and row["numpy"]["max_rel_err"] <= bench.REL_TOL
    assert row["stages_match_predictor_max_abs"] < 1e-5  # the timed stages compose to the predictor
    res = {"config": dataclasses.asdict(cfg), "database_size": model.db.size, "scene_test_queries": queries.size,
           "grid": list(model.cfg.map.grid.shape), "chunk": model.cfg.chunk, "predictor_workers": 1,
           "machine": bench.machine_info(), "batches": {"8": row}}
    md = bench_report.to_markdown(res)
    assert md.startswith("# Benchmark") and "| 8 |" in md and "not run" in md  # no SciPy pool here


def _numpy_top_k(q, db, k):
    """Independent reference: the k nearest database rows of each query by float64 Euclidean
    distance (stable order), and those distances."""
    d = np.sqrt(((q.astype(np.float64)[:, None] - db.astype(np.float64)[None]) ** 2).sum(-1))  # [B, N]
    idx = np.argsort(d, axis=1, kind="stable")[:, :k]
    return idx, np.take_along_axis(d, idx, axis=1)


@pytest.mark.slow
def test_matching_bench_times_every_mode_on_the_same_queries():
    rng = np.random.default_rng(0)
    db = rng.normal(0, 2, (500, 6)).astype(np.float32)
    q = rng.normal(0, 2, (60, 6)).astype(np.float32)
    matcher = build_matcher(db, n_reps=6)
    res = bench_matching.time_modes(matcher, q, repeats=1)
    assert set(bench_matching.MODES) <= set(res)
    # the bench's reference, brute force (what every mode's exact_equal and recall_at_k are
    # relative to), is the true top-k
    ref_idx, ref_res = _numpy_top_k(q, db, 3)
    brute = match(matcher, q, 3, bench_matching._MODE["brute"])
    np.testing.assert_array_equal(brute.idx, ref_idx)
    np.testing.assert_allclose(brute.res, ref_res, rtol=1e-5)
    assert res["exact_pruned"]["exact_equal"]
    assert res["exact_pruned"]["recall_at_k"] == 1.0
    fast = match(matcher, q, 3, "fast", delta=2.0)
    assert res["fast"]["recall_at_k"] == pytest.approx(bench_matching.recall_at_k(fast.idx, ref_idx))
    assert 0.0 < res["fast"]["recall_at_k"] <= 1.0 and res["fast"]["fraction_scored"] < 1.0
    assert all(r["s_per_query"] > 0 for k, r in res.items() if k != "_wall_s")
    res.pop("_wall_s")
    md = "\n".join(bench_report.matching_lines({"matching": dict(scene="toy", n_structures=500, n_queries=60, k=3,
                                                                   repeats=1, **res)}))
    assert "| exact_pruned |" in md and "| fast | 2.0 |" in md
