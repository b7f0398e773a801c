"""Figures 5 and 10 of the paper for our implementation (p = 12, sgan protocol, test splits).

Writes, under ``results/figures/``:

* ``fig10_<scene>.png`` for each of the five scenes: cvm, simk, pfmap and pfmap_plus against
  the truth for 15 test samples spread over the sequence (``plots.spread_samples``), in
  world coordinates over the scene's obstacles (eth and hotel have obstacle maps).
* ``fig10_gc.png``: the same on Grand Central (``data.gc``, the paper's own figure-10 scene;
  windows as in ``motion_report.py``'s cross-site table) for cvm, linear, simk, pfmap and
  pfmap_plus (ETH/UCY database of every training file, pfmap_plus's POOLED values). A check
  only: nothing is chosen on it. No obstacle map exists; every 4th track is drawn in grey.
* ``fig5_<scene>_<i>.png`` for four samples chosen by the rule below on pfmap's gain, each
  drawn with ``plots.plot_sample`` (what ``pfmap show --scene S --sample i`` draws), and
  ``fig5_selection.csv`` (the candidates' per-sample ADEs and why each was chosen).
* ``fig5_plus_<scene>_<i>.png`` and ``fig5_plus_selection.csv``: the same rule on
  pfmap_plus's gain, drawn by ``plot_sample`` with pfmap_plus's ``MotionModel`` (its scaled
  map, goal bowl, descended path and walked trajectory).

Selection rule for figure 5 (over the evaluated samples of all scenes that move at least
2 m in the future and have a neighbour visible at the last observed step), with
``gain = ADE(cvm) - ADE(M)`` for the model M drawn:
  1. the largest gain;
  2. the largest gain in a scene other than 1's;
  3. the largest loss (most negative gain);
  4. the sample whose gain is the median (a typical case).

To keep CPU time in minutes, each scene is evaluated on at most ``MAX_SAMPLES`` test
samples taken at an even stride (all of eth and hotel; a stride for the others).

Finally the list of figures and both selection tables are written into ``motion.md`` beside
``--out`` (``results/motion.md``) between ``FIG_START`` and ``FIG_END`` (appended once if the
markers are missing; ``motion_report.py`` keeps the block when it rewrites the file).

Usage: ``python experiments/figures.py [scenes] [gc] [--max-samples N] [--out results/figures]``
(default: both parts; the report block lists whatever figures exist).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import pandas as pd

from pfmap_jax import methods as m
from pfmap_jax.data.gc import grand_central_batch, grand_central_tracks
from pfmap_jax.data.readers import SCENES, bundled_obstacles, file_stem, read_trajectories, split_files
from pfmap_jax.data.windows import WindowConfig, scene_batch
from pfmap_jax.harness import plots
from pfmap_jax.harness.agent_scores import world_future
from pfmap_jax.methods.pfmap import model_from_context
from pfmap_jax.methods.plus import plus_model

MAX_SAMPLES = 3000
METHODS = ("linear", "cvm", "simk", "pfmap", "pfmap_plus")
FIG10 = ("cvm", "simk", "pfmap", "pfmap_plus")
GC_METHODS = ("cvm", "linear", "simk", "pfmap", "pfmap_plus")
BASELINES = ("linear", "cvm", "simk")  # drawn on figure 5's final panel
FIG_START, FIG_END = "<!-- figures:start -->", "<!-- figures:end -->"  # also in motion_report.py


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


def select(df: pd.DataFrame, model: str) -> list:
    """The four samples of figure 5 for ``model`` (module docstring's rule): [(row, why)]."""
    df = df.assign(gain=df["ade_cvm"] - df[f"ade_{model}"])
    pool = df[(df["travel"] >= 2.0) & df["neighbour_now"]]
    best = pool.loc[pool["gain"].idxmax()]
    other = pool[pool["scene"] != best["scene"]]
    best2 = other.loc[other["gain"].idxmax()]
    worst = pool.loc[pool["gain"].idxmin()]
    med = pool.loc[(pool["gain"] - pool["gain"].median()).abs().idxmin()]
    return [(best, f"rule 1: largest gain ADE(cvm) - ADE({model}) = {best['gain']:.2f} m over {len(pool)} samples"),
            (best2, f"rule 2: largest gain outside {best['scene']} = {best2['gain']:.2f} m"),
            (worst, f"rule 3: largest loss, {model} worse than cvm by {-worst['gain']:.2f} m"),
            (med, f"rule 4: median gain = {med['gain']:.2f} m (a typical sample)")]


def draw_fig5(chosen: list, state: dict, window: WindowConfig, model_name: str, out: Path, prefix: str) -> None:
    """``plot_sample`` of each chosen sample for ``model_name``; writes ``<prefix>selection.csv``."""
    sel = []
    for row, why in chosen:
        batch, predictors = state[row["scene"]]
        ctx = m.Context(window=window, scene=row["scene"])
        model = plus_model(ctx) if model_name == "pfmap_plus" else model_from_context(ctx)
        path = out / f"{prefix}{row['scene']}_{int(row['sample'])}.png"
        plots.plot_sample(batch, int(row["sample"]), model, {k: predictors[k] for k in BASELINES}, path, title=why)
        sel.append({**row.to_dict(), "why": why, "file": path.name})
        print(f"wrote {path}: {why}", flush=True)
    pd.DataFrame(sel).to_csv(out / f"{prefix}selection.csv", index=False, float_format="%.4f")


def scenes_part(max_samples: int, out: Path, t0: float) -> None:
    """fig10 of the five scenes and both sets of figure-5 panels."""
    window = WindowConfig(pred_len=12)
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
            scene, batch, {k: preds[k] for k in FIG10}, out / f"fig10_{scene}.png",
            idx=sub[idx], obstacles=scene_obstacles(scene), background=scene_tracks(scene),
            title=(f"mean ADE over the {len(sub)} evaluated samples: "
                   + ", ".join(f"{k} {ade[k].mean():.2f} m" for k in FIG10)),
        )
        print(f"{scene}: {len(sub)}/{batch.size} samples, fig10 samples {drawn.tolist()} "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
    df = pd.DataFrame(rows)
    draw_fig5(select(df, "pfmap"), state, window, "pfmap", out, "fig5_")
    draw_fig5(select(df, "pfmap_plus"), state, window, "pfmap_plus", out, "fig5_plus_")


def gc_part(out: Path, t0: float) -> None:
    """fig10 on Grand Central: 15 spread windows of ``motion_report``'s GC batch."""
    window = WindowConfig(pred_len=12)
    tracks = grand_central_tracks()
    batch = grand_central_batch(window, tracks=tracks)
    idx = plots.spread_samples(batch, 15)
    part = batch.take(idx)
    ctx = m.Context(window=window)  # no scene: every ETH/UCY training file, POOLED values
    preds = {}
    for name in GC_METHODS:
        full = np.full((batch.size, window.pred_len, 2), np.nan)
        full[idx] = m.make(name, ctx)(part)
        preds[name] = full
        print(f"gc {name} ({time.perf_counter() - t0:.0f} s)", flush=True)
    background = [g[["x", "y"]].to_numpy() for k, (_, g) in enumerate(tracks.groupby("agent_id")) if k % 4 == 0]
    plots.plot_scene("grand_central", batch, preds, out / "fig10_gc.png", idx=idx, background=background,
                     title=(f"{len(idx)} of the {batch.size} windows scored in results/motion.md section 3 "
                            "(a check, never used for selection); no obstacle map, grey: every 4th track"))
    print(f"wrote {out / 'fig10_gc.png'}: windows {idx.tolist()}", flush=True)


def _selection_table(csv: Path, model: str) -> list[str]:
    sel = pd.read_csv(csv)
    md = [f"| file | scene | sample | travel m | ADE cvm | ADE {model} | gain | why |", "|---|---|---|---|---|---|---|---|"]
    for _, r in sel.iterrows():
        md.append(f"| [{r['file']}](figures/{r['file']}) | {r['scene']} | {int(r['sample'])} | {r['travel']:.2f} | "
                  f"{r['ade_cvm']:.3f} | {r[f'ade_{model}']:.3f} | {r['gain']:+.3f} | {r['why'].split(':')[0]} |")
    return md


def report_block(out: Path) -> str:
    """The figures section of motion.md: links to what exists under ``out``, selection tables."""
    rel = lambda p: f"[{p.name}](figures/{p.name})"  # noqa: E731  motion.md sits beside figures/
    md = [FIG_START, "## 4. Figures (test splits, p = 12; written by `experiments/figures.py`)", "",
          "Figure 10, predictions over the scene (15 samples spread over each test sequence; pfmap and "
          "pfmap_plus solid, baselines dashed): "
          + ", ".join(rel(out / f"fig10_{s}.png") for s in SCENES if (out / f"fig10_{s}.png").exists()) + ".", ""]
    if (out / "fig10_gc.png").exists():
        md += [f"Grand Central (cross-site check, never used for selection): {rel(out / 'fig10_gc.png')} "
               "(cvm, linear, simk, pfmap, pfmap_plus).", ""]
    for model, prefix in (("pfmap_plus", "fig5_plus_"), ("pfmap", "fig5_")):
        csv = out / f"{prefix}selection.csv"
        if csv.exists():
            md += [f"Figure 5 panels for {model} (`plot_sample`, as `pfmap show`), chosen by the rule of "
                   f"`experiments/figures.py` on gain = ADE(cvm) − ADE({model}) over samples that travel ≥ 2 m with "
                   f"a neighbour visible now (`{csv.name}`):", "", *_selection_table(csv, model), ""]
    return "\n".join(md + [FIG_END])


def update_report(block: str, path: Path) -> None:
    """Replace the marked block of ``path`` (or append it once at the end); nothing else changes.
    Skipped where ``path`` does not exist (an ``--out`` outside results/)."""
    if not path.exists():
        print(f"no {path}: figures block not written")
        return
    text = path.read_text()
    if FIG_START in text and FIG_END in text:
        head, rest = text.split(FIG_START, 1)
        text = head + block + rest.split(FIG_END, 1)[1]
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    path.write_text(text)
    print(f"updated the figures block of {path}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("parts", nargs="*", help="scenes and/or gc (default: both)")
    ap.add_argument("--max-samples", type=int, default=MAX_SAMPLES)
    ap.add_argument("--out", type=Path, default=Path("results/figures"))
    args = ap.parse_args()
    parts, t0 = args.parts or ["scenes", "gc"], time.perf_counter()
    if set(parts) - {"scenes", "gc"}:
        ap.error(f"unknown part(s) {', '.join(sorted(set(parts) - {'scenes', 'gc'}))}; choose scenes, gc")
    args.out.mkdir(parents=True, exist_ok=True)
    if "gc" in parts:
        gc_part(args.out, t0)
    if "scenes" in parts:
        scenes_part(args.max_samples, args.out, t0)
    update_report(report_block(args.out), args.out.parent / "motion.md")
    print(f"done in {time.perf_counter() - t0:.0f} s")
