"""Figures 5 and 10 of the paper for our implementation (p = 12, sgan protocol).

Writes, under ``results/figures/``:

* ``fig10_<scene>.png`` for each of the five scenes: pfmap, cvm and simk against the
  truth for 15 test samples spread over the sequence (``plots.spread_samples``), in
  world coordinates over the scene's obstacles (eth and hotel have obstacle maps).
* ``fig5_<scene>_<i>.png`` for four samples chosen by the rule below, each drawn with
  ``plots.plot_sample`` (the same figure ``pfmap show --scene S --sample i`` draws).
* ``fig5_selection.csv``: the candidates' per-sample ADEs and why each was chosen.

Selection rule for figure 5 (over the evaluated samples of all scenes that move at
least 2 m in the future and have a neighbour visible at the last observed step):
  1. the largest gain ``ADE(cvm) - ADE(pfmap)``;
  2. the largest gain in a scene other than 1's;
  3. the largest loss (most negative gain);
  4. the sample whose gain is the median (a typical case).

To keep CPU time in minutes, each scene is evaluated on at most ``MAX_SAMPLES`` test
samples taken at an even stride (all of eth and hotel; a stride for the others).

Usage: ``python experiments/figures.py [--max-samples N] [--out results/figures]``
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import pandas as pd

from pfmap_jax import methods as m
from pfmap_jax.data.readers import SCENES, bundled_obstacles, file_stem, read_trajectories, split_files
from pfmap_jax.data.windows import WindowConfig, scene_batch
from pfmap_jax.harness import plots
from pfmap_jax.harness.evaluate import world_future
from pfmap_jax.methods.pfmap import model_from_context

MAX_SAMPLES = 3000
METHODS = ("linear", "cvm", "simk", "pfmap")


def subset(n: int, cap: int) -> np.ndarray:
    """Evenly strided indices, at most ``cap`` of ``range(n)``."""
    return np.arange(n) if n <= cap else np.unique(np.linspace(0, n - 1, cap).round().astype(int))


def scene_obstacles(scene: str):
    """World obstacles of every sequence of the scene's test split (empty where none)."""
    segs, circs = [], []
    for path in split_files(scene, "test"):
        s, c = bundled_obstacles(file_stem(path))
        segs.append(s)
        circs.append(c)
    segs, circs = np.concatenate(segs), np.concatenate(circs)
    return (segs, circs) if len(segs) or len(circs) else None


def scene_tracks(scene: str) -> list:
    """Every agent's world track of the scene's test files (faint background)."""
    out = []
    for path in split_files(scene, "test"):
        df = read_trajectories(path)
        for _, g in df.groupby("agent_id"):
            out.append(g[["x", "y"]].to_numpy())
    return out


def main(max_samples: int, out: Path) -> None:
    t0 = time.perf_counter()
    window = WindowConfig(pred_len=12)
    out.mkdir(parents=True, exist_ok=True)
    rows, state = [], {}
    for scene in SCENES:
        batch = scene_batch(scene, "test", window)
        sub = subset(batch.size, max_samples)
        part = batch.take(sub)
        ctx = m.Context(window=window, scene=scene)
        predictors = {name: m.make(name, ctx) for name in METHODS}
        preds = {}
        for name, predictor in predictors.items():
            full = np.full((batch.size, window.pred_len, 2), np.nan)
            full[sub] = predictor(part)
            preds[name] = full
        truth = world_future(batch)
        ade = {name: plots.per_sample_ade(p[sub], truth[sub]) for name, p in preds.items()}
        travel = np.linalg.norm(part.fut[:, -1], axis=-1)
        nbr_now = part.nbr_mask[:, :, -1].any(axis=1)
        for r, j in enumerate(sub):
            rows.append({"scene": scene, "sample": int(j), "travel": travel[r], "neighbour_now": bool(nbr_now[r]),
                         **{f"ade_{name}": float(ade[name][r]) for name in METHODS}})
        state[scene] = (batch, predictors)
        idx = plots.spread_samples(part, 15)
        drawn = plots.plot_scene(
            scene, batch, {k: preds[k] for k in ("cvm", "simk", "pfmap")}, out / f"fig10_{scene}.png",
            idx=sub[idx], obstacles=scene_obstacles(scene), background=scene_tracks(scene),
            title=(f"mean ADE over the {len(sub)} evaluated samples: "
                   + ", ".join(f"{k} {ade[k].mean():.2f} m" for k in ("cvm", "simk", "pfmap"))),
        )
        print(f"{scene}: {len(sub)}/{batch.size} samples, fig10 samples {drawn.tolist()} "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)

    df = pd.DataFrame(rows)
    df["gain"] = df["ade_cvm"] - df["ade_pfmap"]
    pool = df[(df["travel"] >= 2.0) & df["neighbour_now"]]
    chosen = []
    best = pool.loc[pool["gain"].idxmax()]
    chosen.append((best, f"rule 1: largest gain ADE(cvm) - ADE(pfmap) = {best['gain']:.2f} m over {len(pool)} samples"))
    other = pool[pool["scene"] != best['scene']]
    best2 = other.loc[other["gain"].idxmax()]
    chosen.append((best2, f"rule 2: largest gain outside {best['scene']} = {best2['gain']:.2f} m"))
    worst = pool.loc[pool["gain"].idxmin()]
    chosen.append((worst, f"rule 3: largest loss, pfmap worse than cvm by {-worst['gain']:.2f} m"))
    med = pool.loc[(pool["gain"] - pool["gain"].median()).abs().idxmin()]
    chosen.append((med, f"rule 4: median gain = {med['gain']:.2f} m (a typical sample)"))

    sel = []
    for row, why in chosen:
        batch, predictors = state[row['scene']]
        model = model_from_context(m.Context(window=window, scene=row['scene']))
        baselines = {k: predictors[k] for k in ("linear", "cvm", "simk")}
        path = out / f"fig5_{row['scene']}_{int(row['sample'])}.png"
        plots.plot_sample(batch, int(row['sample']), model, baselines, path, title=why)
        sel.append({**row.to_dict(), "why": why, "file": path.name})
        print(f"wrote {path}: {why}", flush=True)
    pd.DataFrame(sel).to_csv(out / "fig5_selection.csv", index=False, float_format="%.4f")
    print(f"done in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--max-samples", type=int, default=MAX_SAMPLES)
    ap.add_argument("--out", type=Path, default=Path("results/figures"))
    args = ap.parse_args()
    main(args.max_samples, args.out)
