"""``pfmap bench`` end to end on a tiny batch: every stage runs, the references agree, the
report renders. A check that the harness works, not a timing (no figure is asserted)."""
from __future__ import annotations

import dataclasses

import numpy as np

from pfmap_jax.data.windows import WindowConfig, scene_batch
from pfmap_jax.harness import bench, bench_matching, bench_report
from pfmap_jax.matching import build_matcher
from pfmap_jax.methods import Context
from pfmap_jax.methods.pfmap import model_from_context


def test_bench_batch_runs_every_stage_and_checks_the_references():
    window = WindowConfig(pred_len=8)
    queries = scene_batch("hotel", "test", window)
    # the pfmap model of the golden and leakage tests (its database and compilation are shared)
    model = model_from_context(Context(window=window, scene="hotel"))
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


def test_matching_bench_times_every_mode_on_the_same_queries():
    rng = np.random.default_rng(0)
    db = rng.normal(0, 2, (500, 6)).astype(np.float32)
    q = rng.normal(0, 2, (60, 6)).astype(np.float32)
    res = bench_matching.time_modes(build_matcher(db, n_reps=6), q, repeats=1)
    assert set(bench_matching.MODES) <= set(res)
    assert res["brute"]["ratio_to_brute"] == 1.0 and res["brute"]["exact_equal"]
    assert res["exact_pruned"]["exact_equal"] and res["exact_pruned"]["recall_at_k"] == 1.0
    assert 0.0 <= res["fast"]["recall_at_k"] <= 1.0 and res["fast"]["fraction_scored"] < 1.0
    assert all(r["s_per_query"] > 0 for k, r in res.items() if k != "_wall_s")
    res.pop("_wall_s")
    md = "\n".join(bench_report.matching_lines({"matching": dict(scene="toy", n_structures=500, n_queries=60, k=3,
                                                                   repeats=1, **res)}))
    assert "| exact_pruned |" in md and "| fast | 2.0 |" in md
