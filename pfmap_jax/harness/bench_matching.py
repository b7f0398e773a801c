"""Matching benchmark: brute force, fast and exact-pruned on the same queries in one run
(host-side; ``results/bench.json``'s ``matching`` section and the database-size rows).

Each mode compiles once, then ``repeats`` interleaved rounds run every mode in turn; figures
are medians in seconds per query. ``recall_at_k``: the share of brute force's k found;
``exact_equal``: idx and res equal brute force's; ``fraction_scored``: structures whose Res was
computed per query over N; ``fraction_computed``: distances the kernel evaluated (whole
tiles); ``replayed_fraction``: queries re-run to settle their answer."""
from __future__ import annotations

import time

import numpy as np

from pfmap_jax.data.database import build_database
from pfmap_jax.data.windows import WindowConfig, scene_batch
from pfmap_jax.matching import match, matcher_for, similarity

MODES = ("brute", "fast", "exact_pruned", "fast_slab")
_MODE = {"brute": "exact", "fast": "fast", "exact_pruned": "exact_pruned", "fast_slab": "fast_slab"}


def recall_at_k(found, ref) -> float:
    """Mean fraction of each row of ref (brute force's top-k) found in the row of found."""
    return float(np.mean([len(set(a) & set(b)) / len(b) for a, b in zip(found, ref)]))


def time_modes(matcher, queries, *, k: int = 3, delta: float = 2.0, repeats: int = 3, modes=MODES,
               extra: dict | None = None) -> dict:
    """{mode: figures} for query descriptors [B, D] (see the module docstring). ``extra``:
    more named variants, {name: keyword arguments of ``match``}, timed in the same rounds."""
    q = np.asarray(queries, np.float32)
    B, N = q.shape[0], matcher.size
    calls = {name: dict(mode=_MODE[name], delta=delta) if name.startswith("fast") else dict(mode=_MODE[name])
             for name in modes}
    calls.update(extra or {})
    run = {name: (lambda kw=kw: match(matcher, q, k, **kw)) for name, kw in calls.items()}
    t0 = time.perf_counter()
    build = {}
    for name, fn in run.items():  # compile
        t = time.perf_counter()
        fn()
        build[name] = time.perf_counter() - t
    secs = {name: [] for name in run}
    out = {}
    for _ in range(repeats):
        for name, fn in run.items():
            t = time.perf_counter()
            out[name] = fn()
            secs[name].append(time.perf_counter() - t)
    ref = out["brute"] if "brute" in out else match(matcher, q, k, "exact")
    med = {name: float(np.median(v)) for name, v in secs.items()}
    res = {}
    for name, r in out.items():
        res[name] = {
            "s_per_query": med[name] / B,
            "ratio_to_brute": med[name] / med["brute"] if "brute" in med else None,
            "recall_at_k": recall_at_k(r.idx, ref.idx),
            "exact_equal": bool(np.array_equal(r.idx, ref.idx) and np.array_equal(r.res, ref.res)),
            "fraction_scored": float(r.scored.mean() / N),
            "fraction_computed": float(r.computed.mean() / N),
            "replayed_fraction": float(r.replayed.mean()),
            "first_call_s": build[name],
            "seconds_per_round": secs[name],
            **{key: v for key, v in calls[name].items() if key != "mode"},
        }
    res["_wall_s"] = time.perf_counter() - t0
    return res


def bench_matching(scene: str = "univ", horizon: int = 12, *, k: int = 3, delta: float = 2.0,
                   repeats: int = 3, progress=print) -> dict:
    """The three modes at a scene's full database on all of its test queries (bench.json's
    ``matching``); also ``fast`` at delta 2.5 (``fast_delta_2.5``, beyond the paper)."""
    window = WindowConfig(pred_len=horizon)
    t = time.perf_counter()
    db = build_database(scene, window)
    m = matcher_for(db)
    build_s = time.perf_counter() - t
    q = np.asarray(similarity.batch_descriptors(scene_batch(scene, "test", window)), np.float32)
    progress(f"matching: {scene} database {db.size}, {len(q)} queries, {repeats} rounds ...")
    res = time_modes(m, q, k=k, delta=delta, repeats=repeats, extra={"fast_delta_2.5": dict(mode="fast", delta=2.5)})
    wall = res.pop("_wall_s")
    for name, r in res.items():
        progress(f"  {name}: {r['s_per_query'] * 1e6:.1f} us/query ({r['ratio_to_brute']:.2f}x brute), "
                 f"recall@{k} {r['recall_at_k']:.3f}")
    return {"scene": scene, "horizon": horizon, "k": k, "n_structures": int(db.size), "n_queries": int(len(q)),
            "repeats": repeats, "index_build_s": build_s, "wall_s": wall, **res}
