"""Cost against batch size and against database size; writes results/scaling_*.csv/png and scaling.md.

    python experiments/scaling.py [--out results] [--report-only]

(The 10^4-10^6 stress test of the matching modes on pooled real data is
``experiments/scaling_db.py``; its section of scaling.md is written from its CSV.)

Batch: every stage of ``pfmap_jax.harness.bench`` (steady state, compile excluded) at growing
batch sizes on the ``univ`` database; the predictor runs with ``chunk = min(1024, B)`` so a
small batch is not padded to a full chunk. Database: the ``univ`` training database
subsampled (every n-th structure), re-indexed, and matching plus the whole predictor timed
at a fixed batch of 1024 queries.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

from pfmap_jax import memo
import pandas as pd

from matching_report import md_table  # experiments/ is on sys.path when run as a script

from pfmap_jax.data.windows import WindowConfig, scene_batch
from pfmap_jax.harness import bench as b
from pfmap_jax.matching import build_matcher, matcher_for
from pfmap_jax.methods import Context
from pfmap_jax.methods.pfmap import model_from_context
from pfmap_jax.models.pfmap import PFMap
from pfmap_jax.types import Database

SCENE = "univ"


def _steady(fn, repeats=3):
    fn()  # compile / warm
    ts = []
    for _ in range(repeats):
        memo.clear_all()  # no call reads an earlier one's matches
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.min(ts))


def batch_scaling(model, queries, sizes):
    rows = []
    cfg = b.BenchConfig(numpy_sample=4, scipy_sample=64, repeats=3, scipy_procs=False)
    for B in sizes:
        print(f"batch {B}", file=sys.stderr, flush=True)
        qb = b.tile_batch(queries, B)
        m = PFMap(model.db, model.matcher, model.params, dataclasses.replace(model.cfg, chunk=min(1024, B)))
        r = b.bench_batch(m, qb, cfg)
        rows.append({"batch": B, **{f"{k}_s": r[k]["run_s"] for k in ("matching", "map", "relaxation",
                                                                     "relaxation_threads", "path", "predictor")}})
    return pd.DataFrame(rows)


def subsample(db: Database, step: int) -> Database:
    idx = np.arange(0, db.descriptor.shape[0], step)
    return Database(*(np.asarray(a)[idx] for a in db))


def db_scaling(model, queries, steps, B=1024):
    qb = b.tile_batch(queries, B)
    rows = []
    for step in steps:
        db = subsample(model.db, step)
        print(f"database {db.descriptor.shape[0]}", file=sys.stderr, flush=True)
        build_matcher(db.descriptor, 28)  # compiles for this N
        t0 = time.perf_counter()
        build_matcher(db.descriptor, 28)  # steady state
        index_s = time.perf_counter() - t0
        matcher = matcher_for(db)
        m = PFMap(db, matcher, model.params, model.cfg)
        match_s = _steady(lambda: m.candidates(qb))
        pred_s = _steady(lambda: m.predict_local(qb), repeats=2)
        scored = float(np.mean(m.candidates(qb)[2]))
        rows.append({"database": int(db.descriptor.shape[0]), "batch": B, "index_build_s": index_s,
                     "matching_s": match_s, "predictor_s": pred_s, "mean_scored": scored})
    return pd.DataFrame(rows)


def plot(df, x, cols, path, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.2))
    for c in cols:
        ax.loglog(df[x], df[c], "o-", label=c.replace("_s", ""))
    x0, x1 = df[x].min(), df[x].max()
    y0 = df[cols[0]].iloc[0]
    ax.loglog([x0, x1], [y0, y0 * x1 / x0], "k--", lw=0.8, label="linear (from first point)")
    ax.set_xlabel(x)
    ax.set_ylabel("seconds (steady state)")
    ax.set_title(title)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def slope(df, x, y):
    return float(np.polyfit(np.log(df[x]), np.log(df[y]), 1)[0])


def pooled_section(out: Path) -> list:
    """The section of ``experiments/scaling_db.py`` (pooled real data, 10^4-10^6), if it ran."""
    if not (out / "scaling_db.csv").is_file():
        return []
    df = pd.read_csv(out / "scaling_db.csv")
    info = json.loads((out / "scaling_db_info.json").read_text())

    def slope(m):
        d = df[df.method == m]
        return float(np.polyfit(np.log(d.n_structures), np.log(d.s_per_query), 1)[0])

    src = ", ".join(f"{s} {n}" for s, n in info["sources"])
    return [
        "## Matching against database size: pooled real data, 10^4 to 10^6 structures",
        "",
        "Written by `experiments/scaling_db.py` (plot `scaling_db.png`). **A stress test, not an accuracy "
        "figure.** How each database was made:",
        "",
        f"- pool: every window ({info['window']}) of every bundled ETH/UCY scene and of Grand Central resampled "
        f"from 1.25 to 2.5 Hz ({info['pool']} structures: {src});",
        f"- queries: {info['queries']};",
        *[f"- {n} structures: {how};" for n, how in info["sizes"].items()],
        "- mirror image: y -> -y in the agent frame (descriptors recomputed).",
        "",
        "One process per size; peak RSS is that process's (database loaded, index built, every mode run). "
        "Times: median of interleaved rounds after a compile call, same queries for every mode.",
        "",
        "Log-log slope of seconds per query against structures: "
        + ", ".join(f"{m} {slope(m):.2f}" for m in df.method.unique()) + ".",
        "",
        md_table(df[["n_structures", "method", "s_per_query", "ratio_to_brute", "recall_at_k", "exact_equal",
                     "fraction_scored", "replayed_fraction", "peak_rss_mib", "n_queries", "index_build_s"]], digits=6),
        "",
    ]


def report(bt, dt, out: Path) -> str:
    """results/scaling.md from the two tables (log-log slopes fitted over all points)."""
    cols = [c for c in bt.columns if c.endswith("_s")]
    lines = [
        "# Scaling",
        "",
        f"Written by `experiments/scaling.py` (scene `{SCENE}`, horizon 12, this 2-core CPU; steady-state "
        "seconds, compile excluded). Plots: `scaling_batch.png`, `scaling_db_univ.png`.",
        "",
        "## Batch size",
        "",
        "Log-log slope of seconds against batch size (1 = linear): "
        + ", ".join(f"{c[:-2]} {slope(bt, 'batch', c):.2f}" for c in cols) + ".",
        "",
        md_table(bt, digits=4),
        "",
        "## Database size: the univ database subsampled (batch 1024)",
        "",
        "Log-log slope against the number of structures: "
        + ", ".join(f"{c} {slope(dt, 'database', c):.2f}" for c in ("predictor_s", "matching_s", "index_build_s",
                                                                      "mean_scored")) + ".",
        "",
        md_table(dt, digits=4),
        "",
    ]
    return "\n".join(lines + pooled_section(out))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "results"))
    ap.add_argument("--batches", default="256,512,1024,2048,4096")
    ap.add_argument("--db-steps", default="16,8,4,2,1")
    ap.add_argument("--report-only", action="store_true", help="rewrite scaling.md from the CSVs in --out")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.report_only:
        (out / "scaling.md").write_text(report(pd.read_csv(out / "scaling_batch.csv"),
                                               pd.read_csv(out / "scaling_db_univ.csv"), out))
        return
    window = WindowConfig(pred_len=12)
    queries = scene_batch(SCENE, "test", window)
    model = model_from_context(Context(window=window, scene=SCENE))

    bt = batch_scaling(model, queries, [int(x) for x in args.batches.split(",")])
    bt.to_csv(out / "scaling_batch.csv", index=False, float_format="%.5f")
    cols = ["predictor_s", "matching_s", "map_s", "relaxation_s", "relaxation_threads_s", "path_s"]
    plot(bt, "batch", cols, out / "scaling_batch.png", f"cost vs batch size ({SCENE}, 2-core CPU)")
    print("batch slopes (log-log):", {c: round(slope(bt, "batch", c), 2) for c in cols})

    dt = db_scaling(model, queries, [int(x) for x in args.db_steps.split(",")])
    dt.to_csv(out / "scaling_db_univ.csv", index=False, float_format="%.5f")
    plot(dt, "database", ["predictor_s", "matching_s", "index_build_s"], out / "scaling_db_univ.png",
         f"cost vs database size ({SCENE}, batch 1024)")
    print("database slopes (log-log):", {c: round(slope(dt, "database", c), 2)
                                         for c in ("predictor_s", "matching_s", "index_build_s", "mean_scored")})
    (out / "scaling.md").write_text(report(bt, dt, out))
    print(bt.to_string(index=False))
    print(dt.to_string(index=False))


if __name__ == "__main__":
    main()
