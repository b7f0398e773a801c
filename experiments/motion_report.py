"""Issue 11's report: results/motion.md (+ motion_test.csv, motion_ablation.csv, motion_gc.csv).

1. **Test splits, read once**, through ``harness.evaluate.evaluate`` (what ``pfmap evaluate``
   runs), sgan protocol, p = 8 and 12: cvm, kinematic, pfmap (paper reading), pfmap_plus
   (leave-one-scene-out values of ``methods/plus.py``); per-scene win counts against cvm;
   a paired bootstrap 95% interval of pfmap_plus - cvm (per-window differences, resampled
   in blocks: all windows of one (file, start frame) together, since windows of the same
   frames share agents; the five-scene mean resamples each scene on its own).
2. **Ablation on the validation splits** (p = 12, at most ``VAL_MAX`` windows per scene by
   even stride): each map term of pfmap_plus off, the issue's "all map terms" set, and the
   design choices (group, grid scaling, pinned goal, walking on past the path's end).
3. **Grand Central** (``data.gc``; never used to choose anything): cvm, linear, simk, pfmap,
   kinematic and pfmap_plus with the ETH/UCY database of every training file and the
   POOLED values (no scene), sgan windows at p = 8 and 12.

Run: ``nice python experiments/motion_report.py``. The figures section (between ``FIG_START``
and ``FIG_END``) is written by ``experiments/figures.py``; a rewrite of motion.md keeps it as it was.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from pfmap_jax import methods
from pfmap_jax.data.gc import grand_central_batch, grand_central_tracks
from pfmap_jax.data.readers import SCENES
from pfmap_jax.data.windows import WindowConfig
from pfmap_jax.harness.agent_scores import world_future
from pfmap_jax.harness.evaluate import evaluate
from pfmap_jax.harness.metrics import summarize

OUT = Path(__file__).resolve().parents[1] / "results"
TEST_METHODS = ["cvm", "kinematic", "pfmap", "pfmap_plus"]
GC_METHODS = ["cvm", "linear", "simk", "pfmap", "kinematic", "pfmap_plus"]
HORIZONS = [8, 12]
N_BOOT, SEED, VAL_MAX = 2000, 0, 2500
FIG_START, FIG_END = "<!-- figures:start -->", "<!-- figures:end -->"  # also in figures.py
MAP_TERMS = "neighbours,candidates,linearity,speed,min_distance"  # the ablation set
ABLATIONS = [
    ("pfmap_plus (all on)", ()),
    *[(f"terms_off={t}", (("terms_off", t),)) for t in
      ("neighbours", "obstacles", "destination", "linearity", "speed", "candidates", "min_distance")],
    (f"terms_off={MAP_TERMS}", (("terms_off", MAP_TERMS),)),
    ("group=0 (no co-motion blend)", (("group", "0"),)),
    ("grid_scaling=0", (("grid_scaling", "0"),)),
    ("goal=pinned (hard end at D)", (("goal", "pinned"),)),
    ("extend=path (walk on past the end)", (("extend", "path"),)),
]


def bootstrap(d: np.ndarray, groups: np.ndarray, rng, n: int = N_BOOT) -> np.ndarray:
    """n block-bootstrap means of per-window differences d [B] (blocks = equal ``groups``)."""
    _, inv = np.unique(groups, return_inverse=True)
    sums = np.bincount(inv, weights=d)
    counts = np.bincount(inv).astype(float)
    idx = rng.integers(0, sums.size, size=(n, sums.size))
    return sums[idx].sum(1) / counts[idx].sum(1)


def _rows(ev, scene: str, method: str, h: int) -> dict:
    """Per-window ADE, FDE, file and start frame of one (scene, method, horizon), in the
    batch's order (the same windows for every method: paired)."""
    ps = ev.per_sample
    r = ps[(ps.scene == scene) & (ps.method == method) & (ps.horizon == h)]
    return {"ade": r["ade"].to_numpy(), "fde": r["fde"].to_numpy(), "file": r["sequence"].to_numpy(),
            "start_frame": r["frame"].to_numpy()}


def fmt(a, f) -> str:
    return f"{a:.3f}/{f:.3f}"


def test_section(ev) -> tuple[list[str], pd.DataFrame]:
    t = ev.table
    md = ["## 1. Test splits (read once, `evaluate`, sgan protocol)", ""]
    for h in HORIZONS:
        md += [f"### p = {h}", "", "| method | " + " | ".join(SCENES) + " | mean | wins vs cvm (ADE, FDE) |",
               "|---|" + "---|" * (len(SCENES) + 2)]
        for m in TEST_METHODS:
            r = t[(t.method == m) & (t.horizon == h)].set_index("scene")
            c = t[(t.method == "cvm") & (t.horizon == h)].set_index("scene")
            wins = "–" if m == "cvm" else (f"{int((r.loc[list(SCENES), 'ade'] < c.loc[list(SCENES), 'ade']).sum())}, "
                                           f"{int((r.loc[list(SCENES), 'fde'] < c.loc[list(SCENES), 'fde']).sum())}")
            md.append(f"| {m} | " + " | ".join(fmt(r.loc[s, "ade"], r.loc[s, "fde"]) for s in [*SCENES, "avg"])
                      + f" | {wins} |")
        md.append("")
    rng = np.random.default_rng(SEED)
    md += ["### pfmap_plus − cvm, paired block bootstrap (95%, blocks = (file, start frame))", "",
           "| p | scene | ΔADE [95%] | ΔFDE [95%] |", "|---|---|---|---|"]
    for h in HORIZONS:
        boots = {"ade": [], "fde": []}
        for s in SCENES:
            a, c = _rows(ev, s, "pfmap_plus", h), _rows(ev, s, "cvm", h)
            groups = np.char.add(np.char.add(a["file"].astype(str), ":"), a["start_frame"].astype(str))
            cells = []
            for k in ("ade", "fde"):
                d = a[k] - c[k]
                b = bootstrap(d, groups, rng)
                boots[k].append(b)
                lo, hi = np.percentile(b, [2.5, 97.5])
                cells.append(f"{d.mean():+.3f} [{lo:+.3f}, {hi:+.3f}]")
            md.append(f"| {h} | {s} | {cells[0]} | {cells[1]} |")
        cells = []
        for k in ("ade", "fde"):
            mean_b = np.mean(boots[k], axis=0)
            pt = np.mean([(_rows(ev, s, "pfmap_plus", h)[k] - _rows(ev, s, "cvm", h)[k]).mean() for s in SCENES])
            lo, hi = np.percentile(mean_b, [2.5, 97.5])
            cells.append(f"**{pt:+.3f} [{lo:+.3f}, {hi:+.3f}]**")
        md.append(f"| {h} | five-scene mean | {cells[0]} | {cells[1]} |")
    secs = pd.Series({k: v for k, v in ev.seconds.items() if k[2] == 12}).groupby(level=1).sum()
    md += ["", "Prediction wall seconds at p = 12 (five test splits, 2-core shared CPU): "
           + ", ".join(f"{m} {secs[m]:.1f}" for m in TEST_METHODS) + ".", ""]
    diag = ev.extra.get("pfmap_plus", {})
    if diag:
        md += ["pfmap_plus diagnostics (test, per scene and horizon): "
               + "; ".join(f"{s} p={h}: {d.n} queries, {d.blocked_start} blocked starts, {d.goal_unreached} goals "
                           f"unreached, {d.scaled} scaled grids, {d.dest_outside_unscaled} D outside the unscaled grid, "
                           f"{d.nonfinite_fallback} non-finite fallbacks" for (s, h), d in sorted(diag.items())), ""]
    return md, t


def ablation_section() -> tuple[list[str], pd.DataFrame]:
    rows = []
    for label, opts in [*ABLATIONS, ("kinematic (no map, no group)", None), ("cvm", None)]:
        method = label.split(" ")[0] if opts is None else "pfmap_plus"
        ev = evaluate([method], horizons=[12], part="val", options=opts or (), progress=False, max_samples=VAL_MAX)
        t = ev.table.set_index("scene")
        rows.append({"variant": label, **{f"{s}_{k}": t.loc[s, k] for s in SCENES for k in ("ade", "fde")},
                     "ade": t.loc["avg", "ade"], "fde": t.loc["avg", "fde"]})
        print(label, rows[-1]["ade"], rows[-1]["fde"], flush=True)
    df = pd.DataFrame(rows)
    base = df.iloc[0]
    md = ["## 2. Ablation of pfmap_plus (validation splits, p = 12, ≤ "
          f"{VAL_MAX} windows per scene by even stride; leave-one-scene-out values)", "",
          "| variant | " + " | ".join(SCENES) + " | mean | ΔFDE vs all on |", "|---|" + "---|" * (len(SCENES) + 2)]
    for _, r in df.iterrows():
        md.append(f"| {r['variant']} | " + " | ".join(fmt(r[f'{s}_ade'], r[f'{s}_fde']) for s in SCENES)
                  + f" | {fmt(r['ade'], r['fde'])} | {r['fde'] - base['fde']:+.4f} |")
    return md + [""], df


def gc_section() -> tuple[list[str], pd.DataFrame]:
    tracks = grand_central_tracks()
    rows = []
    for h in HORIZONS:
        window = WindowConfig(pred_len=h)
        b = grand_central_batch(window, tracks=tracks)
        truth = world_future(b)
        for m in GC_METHODS:
            pred = methods.make(m, methods.Context(window=window))(b)
            assert np.isfinite(pred).all(), m
            rows.append({"horizon": h, "method": m, **summarize(pred, truth)})
            print("gc", h, m, rows[-1]["ade"], rows[-1]["fde"], flush=True)
    df = pd.DataFrame(rows)
    md = ["## 3. Grand Central cross-site check (never used to choose anything)", "",
          "1.25 Hz resampled to 0.4 s inside each track (`pfmap_jax/data/gc.py`), sgan windows in every 4th "
          "block of 500 steps, at most 3000 windows by stride; database = every ETH/UCY training file; "
          "pfmap_plus and kinematic with the POOLED values (no scene).", "",
          "| p | n | " + " | ".join(GC_METHODS) + " |", "|---|---|" + "---|" * len(GC_METHODS)]
    for h in HORIZONS:
        r = df[df.horizon == h].set_index("method")
        md.append(f"| {h} | {int(r.loc['cvm', 'n'])} | " + " | ".join(fmt(r.loc[m, "ade"], r.loc[m, "fde"])
                                                                       for m in GC_METHODS) + " |")
    return md + [""], df


def figures_block(path: Path) -> list[str]:
    """The block ``experiments/figures.py`` wrote into ``path`` (kept on a rewrite), or []."""
    text = path.read_text() if path.exists() else ""
    if FIG_START not in text or FIG_END not in text:
        return []
    return ["", FIG_START + text.split(FIG_START, 1)[1].split(FIG_END, 1)[0] + FIG_END]


def main():
    """``python experiments/motion_report.py [test] [ablation] [gc]`` (default: all three, into
    results/motion.md; a subset writes results/motion_<parts>.md). The file is rewritten after
    each section, so a finished section is never lost."""
    t0 = time.perf_counter()
    parts = sys.argv[1:] or ["test", "ablation", "gc"]
    name = "motion.md" if parts == ["test", "ablation", "gc"] else f"motion_{'_'.join(parts)}.md"
    md = ["# Motion from the map (issue 11): pfmap_plus against constant velocity", "",
          "Written by `experiments/motion_report.py`; ADE/FDE in metres. Parameters: "
          "`results/motion_selection.md` (validation only).", ""]

    kept = figures_block(OUT / name)

    def flush():
        tail = [f"Generated in {time.perf_counter() - t0:.0f} s (wall, shared 2-core CPU).", *kept]
        (OUT / name).write_text("\n".join(md + tail) + "\n")

    if "test" in parts:
        ev = evaluate(TEST_METHODS, horizons=HORIZONS, progress=False, per_sample=True)
        sec, t = test_section(ev)
        t.to_csv(OUT / "motion_test.csv", index=False, float_format="%.4f")
        md += sec
        flush()
        print("\n".join(sec), flush=True)
    if "ablation" in parts:
        sec, df = ablation_section()
        df.to_csv(OUT / "motion_ablation.csv", index=False, float_format="%.4f")
        md += sec
        flush()
    if "gc" in parts:
        sec, df = gc_section()
        df.to_csv(OUT / "motion_gc.csv", index=False, float_format="%.4f")
        md += sec
        flush()
    print("\n".join(md))


if __name__ == "__main__":
    main()
