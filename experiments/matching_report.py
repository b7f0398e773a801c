"""Matching report: pruning, recall and speed of the representative trees; figure 12;
Sim-1 / Sim-k accuracy.

    python experiments/matching_report.py [--out results] [--fig12-queries 1500]

Writes ``matching.md``, ``fig12_representatives.csv`` and ``fig12_representatives.png``.
All timings are wall seconds measured in this run, after a warm-up call that compiles
the kernels (CPU; other processes may share the machine).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import pandas as pd

from pfmap_jax import matching
from pfmap_jax.data.database import build_database
from pfmap_jax.data.readers import SCENES
from pfmap_jax.data.windows import WindowConfig, scene_batch
from pfmap_jax.harness.evaluate import evaluate
from pfmap_jax.matching import matcher_for, similarity

K = 3
DELTA = 2.0


def recall(a, b):
    """Mean fraction of the rows of b (exact top-k) found in the rows of a."""
    return float(np.mean([len(set(x) & set(y)) / len(y) for x, y in zip(a, b)]))


def timed(fn):
    fn()  # compile / warm
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def pruning_table(window):
    rows, cache = [], {}
    for scene in SCENES:
        db = build_database(scene, window)
        m = matcher_for(db)
        q = np.asarray(similarity.batch_descriptors(scene_batch(scene, "test", window)))
        ex, t_ex = timed(lambda: matching.match(m, q, K, "exact"))
        fa, t_fa = timed(lambda: matching.match(m, q, K, "fast", delta=DELTA))
        cap = db.size // 20
        lim = matching.match(m, q, K, "fast", delta=DELTA, capacity=cap)
        sizes = np.asarray(m.group_size)
        rows.append(
            {
                "scene": scene,
                "N": db.size,
                "queries": len(q),
                "largest group": int(sizes.max()),
                "mean scored": float(fa.scored.mean()),
                "fraction scored": float(fa.scored.mean() / db.size),
                "recall@3": recall(fa.idx, ex.idx),
                "top-1 same": float(np.mean(fa.idx[:, 0] == ex.idx[:, 0])),
                "3rd best <= delta": float(np.mean(ex.res[:, 2] <= DELTA)),
                "median best Res": float(np.median(ex.res[:, 0])),
                "exact s": t_ex,
                "fast s": t_fa,
                "fast/exact time": t_fa / t_ex,
                "cap N/20: overflow": float(lim.overflow.mean()),
                "cap N/20: recall@3": recall(lim.idx, ex.idx),
            }
        )
        cache[scene] = (db, q, ex)
        print(f"  {scene}: N={db.size} B={len(q)} scored {rows[-1]['fraction scored']:.3f} "
              f"recall {rows[-1]['recall@3']:.3f} time fast {t_fa:.2f}s exact {t_ex:.2f}s", flush=True)
    df = pd.DataFrame(rows)
    avg = {c: (df[c].mean() if df[c].dtype.kind in "fi" else "avg") for c in df.columns}
    avg["scene"] = "avg"
    return pd.concat([df, pd.DataFrame([avg])], ignore_index=True), cache


def fig12(cache, n_queries, seed=0):
    rows = []
    rng = np.random.default_rng(seed)
    for scene, (db, q, ex) in cache.items():
        sub = np.sort(rng.choice(len(q), min(n_queries, len(q)), replace=False))
        for m_reps in range(5, 41, 5):
            m = matching.build_matcher(db.descriptor, m_reps)
            fa = matching.match(m, q[sub], K, "fast", delta=DELTA)
            rows.append(
                {
                    "scene": scene,
                    "n_reps": m_reps,
                    "N": db.size,
                    "queries": len(sub),
                    "mean_scored": float(fa.scored.mean()),
                    "fraction_scored": float(fa.scored.mean() / db.size),
                    "recall3": recall(fa.idx, ex.idx[sub]),
                }
            )
        print(f"  fig12 {scene} done", flush=True)
    df = pd.DataFrame(rows)
    pooled = df.groupby("n_reps", as_index=False).agg(
        mean_scored=("mean_scored", "mean"), fraction_scored=("fraction_scored", "mean"),
        recall3=("recall3", "mean"), N=("N", "mean"), queries=("queries", "sum"),
    )
    pooled["scene"] = "pooled"
    return pd.concat([df, pooled[df.columns]], ignore_index=True)


def plot(df, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    for scene, g in df.groupby("scene", sort=False):
        style = dict(color="k", lw=2.5) if scene == "pooled" else dict(lw=1.2, alpha=0.8)
        a1.plot(g["n_reps"], g["mean_scored"], marker="o", label=scene, **style)
        a2.plot(g["n_reps"], g["fraction_scored"] * 100, marker="o", label=scene, **style)
    a1.set_xlabel("representatives m")
    a1.set_ylabel("structures scored per query (mean)")
    a2.set_xlabel("representatives m")
    a2.set_ylabel("% of the database scored")
    a1.set_title(f"Figure 12 analogue (delta = {DELTA:g}, k = {K})")
    a2.legend(fontsize=8)
    for a in (a1, a2):
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def speed_prose(prune, dim: int) -> str:
    """The wall-time comparison in words, from this run's per-scene ratios (never fixed text)."""
    per = prune[prune.scene != "avg"]
    ratio = per["fast/exact time"]
    faster = per[ratio < 1.0]
    slower = per[ratio >= 1.0]
    lead = (f"In wall time the fast path beats brute force on {len(faster)} of {len(per)} scenes "
            f"(fast/exact {ratio.min():.2f}x to {ratio.max():.2f}x"
            + (f"; slower on {', '.join(f'{r.scene} ({int(r.queries)} test queries)' for r in slower.itertuples())}"
               if len(slower) else "") + ").")
    return (lead + f""" Brute force is one dense matrix
product per chunk (|q|^2 + |a|^2 - 2 q.a, D = {dim}), which XLA runs at BLAS speed. The fast path
lays each representative's members out sorted by their Res to it, so a query's +-delta range is
one contiguous slab scored by a dense product too; it pays the m representative distances and a
top-k merge per slab, a fixed cost per query (and per compiled call) that a short test split
may not repay. The paper's saving is counted in structures visited ("search
times"), which the table reports as "fraction scored"; how the two grow with the database size
is in `scaling.md` and `bench.md` (matching against database size).
""")


def md_table(df, digits=3):
    def fmt(v):
        if isinstance(v, (float, np.floating)) and float(v).is_integer() and abs(v) >= 100:
            return f"{int(v)}"
        if isinstance(v, (float, np.floating)):
            return f"{v:.{digits}f}" if abs(v) < 1e4 else f"{v:.0f}"
        return str(v)

    head = "| " + " | ".join(df.columns) + " |"
    sep = "|" + "|".join("---" for _ in df.columns) + "|"
    body = ["| " + " | ".join(fmt(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join([head, sep, *body])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="results")
    ap.add_argument("--fig12-queries", type=int, default=1500)
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()

    print("pruning / recall / speed (p = 12)", flush=True)
    w12 = WindowConfig(pred_len=12)
    prune, cache = pruning_table(w12)

    print("figure 12 sweep", flush=True)
    f12 = fig12(cache, args.fig12_queries)
    f12.to_csv(out / "fig12_representatives.csv", index=False, float_format="%.4f")
    plot(f12, out / "fig12_representatives.png")

    print("Sim-1 / Sim-k", flush=True)
    ev = evaluate(["cvm", "sim1", "simk"], horizons=[8, 12], progress=False)
    ev_u = evaluate(["simk"], horizons=[8, 12], options=(("weights", "uniform"),), progress=False)
    ev_x = evaluate(["sim1", "simk"], horizons=[12], options=(("match", "exact"),), progress=False)
    t_u = ev_u.table.assign(method="simk (uniform weights)")
    t_x = ev_x.table.assign(method=ev_x.table["method"] + " (exact matching)")
    sim = pd.concat([ev.table, t_u, t_x], ignore_index=True)
    sim = sim.sort_values(["horizon", "method"], kind="stable")
    sim_avg = sim[sim.scene == "avg"][["method", "horizon", "ade", "fde"]]
    sim_wide = sim.pivot_table(index=["method", "horizon"], columns="scene", values=["ade", "fde"], sort=False)
    cols = [(m, s) for m in ("ade", "fde") for s in list(SCENES) + ["avg"]]
    sim_wide = sim_wide[cols]
    sim_wide.columns = [f"{m.upper()} {s}" for m, s in cols]
    sim_wide = sim_wide.reset_index()

    pooled = f12[f12.scene == "pooled"][["n_reps", "mean_scored", "fraction_scored", "recall3"]]
    best_m = int(pooled.loc[pooled.mean_scored.idxmin(), "n_reps"])
    a = prune[prune.scene == "avg"].iloc[0]
    elapsed = time.perf_counter() - t_start
    text = f"""# Matching: representative trees vs brute force, figure 12, Sim-1 / Sim-k

Generated by `python experiments/matching_report.py` ({elapsed:.0f} s on this machine's CPU).
Protocol `sgan`; database = the scene's training split (validation split not included);
queries = the scene's whole test split. Res is the RMS history difference per point,
neighbour terms included, in decimetres (`pfmap_jax/matching/similarity.py`); delta = {DELTA:g},
k = {K}, m = 28 representatives by farthest-point sampling, no capacity limit unless said.

## Pruning, recall and speed (p = 12)

"mean scored" counts the m representatives plus the members of the searched windows.
"recall@3" is the fraction of the exact top-3 that the fast path returns; "3rd best <=
delta" is the share of queries for which the fast path is *guaranteed* exact (Res is a
metric). Times: all test queries of the scene, wall seconds, same run, after warm-up.
"cap N/20" repeats the fast path with a static budget of N/20 window slots per query.

{md_table(prune)}

Average: **{a['fraction scored'] * 100:.1f}%** of the database scored per query (paper: about
10%), recall@3 **{a['recall@3']:.3f}**, fast/exact wall time **{a['fast/exact time']:.1f}x**.

{speed_prose(prune, cache['eth'][0].descriptor.shape[1])}
Recall is lowest on eth, whose test walkers are faster than anything in the
training data: their best matches are far (large Res) and fall outside the +-delta
windows more often.

## Figure 12: structures scored vs number of representatives

{args.fig12_queries} random test queries per scene (fixed seed; univ and zara2 subsampled
from 24334 / 5833), delta = {DELTA:g}. Pooled = mean of the five scenes' means.
Full table: `fig12_representatives.csv`; plot: `fig12_representatives.png`.

{md_table(pooled.rename(columns={"mean_scored": "mean scored", "fraction_scored": "fraction", "recall3": "recall@3"}))}

Fewest scored at m = {best_m} (pooled: {pooled.mean_scored.min():.0f} structures,
{pooled.fraction_scored.min() * 100:.1f}%); at m = 28 (Table 1) {np.interp(28, pooled.n_reps, pooled.fraction_scored) * 100:.1f}%
(interpolated), from {pooled.fraction_scored.iloc[0] * 100:.1f}% at m = 5 to
{pooled.fraction_scored.iloc[-1] * 100:.1f}% at m = 40; recall@3 stays within
{pooled.recall3.min():.3f}-{pooled.recall3.max():.3f}. The paper reports a fall from 5 to 25 and
a rise beyond (minimum near 25, 3024 of 30536 = 10% scored), explaining the fall by
shallower trees. We count structures whose Res is computed, not tree nodes visited, so
tree height does not enter: a query searches every tree, and each tree contributes the
members in a shell of width 2 delta around its representative; splitting the database
into more trees adds more shells (and m representative evaluations), so the count does
not fall with m here. The paper's curve is not reproduced under this counting.

## Sim-1 / Sim-k (ADE / FDE, metres)

Sim-1: the best match's future. Sim-k: k = 3, weights w_i ~ 1 / (Res_i + 1) (Res in
decimetres; eps = 1 keeps a perfect match finite), normalised; the uniform-weight mean
is shown too. Matching is the fast path (delta = 2) unless "(exact matching)". CVM for
reference.

{md_table(sim_wide)}

Averages over the five scenes:

{md_table(sim_avg)}
"""
    (out / "matching.md").write_text(text)
    print(f"wrote {out}/matching.md ({elapsed:.0f} s)")


if __name__ == "__main__":
    main()
