"""Learn pfmap_plus's weights by gradient, per leave-one-out scene, and compare them with the
hand weights on validation, clean and with tracker noise (results/motion_tuning.md,
motion_tuning.csv, motion_tuning_steps.csv, tuning/motion_<scene>.json).

For each benchmark scene S: the model is today's ``pfmap_plus`` for S (``methods.plus``:
``plus_config`` with S's velocity row, the hand weights ``PLUS_LOSO[S]`` and the paper's map
weights as the start). Training windows: S's TRAINING split (``scene_batch(S, "train")``: the
training files of the other four scenes' sequences), ``N_TRAIN`` windows drawn per noise level
(disjoint draws) from the split with Gaussian noise of sigma = 0, 0.05, 0.1 m on every
position (``harness.noise``, noise seed ``TRAIN_SEED``; scored against the clean futures).
Fit: ``tune.motion_fit.fit_motion`` (soft loss, adam, ``FIT``). Early stopping: the hard model
on S's whole VALIDATION split at the same three noise levels (noise seed 0, as
``pfmap evaluate --noise``), criterion ``"worst"``: the largest change of ADE + FDE against
the hand weights over the three levels, so a checkpoint is taken only when it is better at
every level; step 0 is the hand weights, so "learned" is the hand weights unless a checkpoint
beat them so. The reported
validation numbers are those checkpoints' (the split that chose the checkpoint: an
optimistic figure for "learned"; ``--params`` on the test splits is the honest one). Test
splits are never read.

With ``--memory`` (scenes univ, zara1, zara2, whose site has other recordings): the same fit
with the scene memory's three weights tuned too (``tune.motion.MEMORY_TUNED``, from S's
``methods.plus.MEMORY_LOSO`` row), every window reading the memory of its site built from
S's training files less its own recording (leave one file out, ``data.sites``'s rule for
validation, applied to the training windows too; clean tracks, ``FRAME_STEP``); the start is
the hand weights with ``MEMORY_LOSO[S]``'s memory weights (applied to every window with a
site memory, of any site). Writes results/motion_tuning_memory.md/.csv and
tuning/motion_memory_<scene>.json (with the memory weights under ``memory``).

``--compare`` appends to motion_tuning_memory.md the memory fit against the two fits without
memory (read from the CSVs).

Run: ``nice python experiments/tune_motion.py [--memory] [scene ...]`` (default: the five, or
the three with memory; ~5 min a scene on the shared 2-core CPU), then ``--compare``.
"""
from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from pfmap_jax.data.readers import SCENES, file_stem, read_trajectories, split_files
from pfmap_jax.data.sites import site_of
from pfmap_jax.data.windows import WindowConfig, concat
from pfmap_jax.harness.noise import noisy_scene_batch
from pfmap_jax.maps.memory import MemoryLayers, build_layers, memory_params
from pfmap_jax.methods import Context
from pfmap_jax.methods.plus import MEMORY_LOSO, PLUS_LOSO, plus_config, plus_options
from pfmap_jax.models import plus as mm
from pfmap_jax.tune.motion import MAP_TUNED, MEMORY_TUNED, TUNED
from pfmap_jax.tune.motion_fit import MotionFitConfig, Windows, fit_motion

OUT = Path(__file__).resolve().parents[1] / "results"
P, N_TRAIN, TRAIN_SEED, SEED = 12, 1024, 1, 0
SIGMAS = (0.0, 0.05, 0.1)
FIT = MotionFitConfig(steps=300, batch_size=128, lr=0.02, eval_every=20, patience=5, criterion="worst", seed=SEED)
MEMORY_FIT = dataclasses.replace(FIT, steps=160, patience=4)  # the memory's fit: a shorter budget (2-core CPU)
LEAVES = list(TUNED) + ["map." + k for k in MAP_TUNED]
MEMORY_SCENES, FRAME_STEP = ("univ", "zara1", "zara2"), 10
MEMORY_LEAVES = ["memory." + k for k in MEMORY_TUNED]


def training_windows(scene: str, window: WindowConfig):
    """``N_TRAIN`` windows of S's training split per noise level, disjoint draws."""
    parts, rng = [], np.random.default_rng(SEED)
    for i, s in enumerate(SIGMAS):
        b, _ = noisy_scene_batch(scene, "train", window, s, TRAIN_SEED)
        if i == 0:
            order = rng.permutation(b.size)
        parts.append(b.take(np.sort(order[i * N_TRAIN:(i + 1) * N_TRAIN])))
    return concat(parts)


def site_memories(scene: str) -> dict:
    """{stem of each of S's training and validation files: its memory layers or None}: the
    training files of S's split at the file's site, less the file's own recording; the layers
    zero-padded to one shape (reads outside a memory are 0 either way), so one program fits all."""
    train = split_files(scene, "train")
    out = {}
    for path in train + split_files(scene, "val"):
        stem = file_stem(path)
        files = [t for t in train if site_of(stem) is not None and site_of(file_stem(t)) == site_of(stem)
                 and file_stem(t) != stem]
        out[stem] = build_layers([read_trajectories(t) for t in files], FRAME_STEP) if files else None
    shape = np.max([m.density.shape for m in out.values() if m is not None], 0)

    def pad(m: MemoryLayers):
        w = [(0, int(shape[0] - m.density.shape[0])), (0, int(shape[1] - m.density.shape[1]))]
        return m._replace(hist=np.pad(m.hist, w + [(0, 0)]), density=np.pad(m.density, w), speed=np.pad(m.speed, w))

    return {k: None if m is None else pad(m) for k, m in out.items()}


def by_file(batch, mems: dict) -> list[Windows]:
    """``batch`` split by source file, each part with its file's memory."""
    return [Windows(batch.take(np.flatnonzero(batch.scene == stem)), mems[stem]) for stem in np.unique(batch.scene)]


def fit_scene(scene: str, memory: bool = False):
    window = WindowConfig(pred_len=P)
    ctx = Context(window=window, scene=scene)
    cfg = plus_config(ctx, plus_options(ctx))
    base = mm.motion_params(**PLUS_LOSO[scene])
    train = training_windows(scene, window)
    vals = [noisy_scene_batch(scene, "val", window, s)[0] for s in SIGMAS]
    base_mem = None
    if memory:
        mems = site_memories(scene)
        train, vals = by_file(train, mems), [by_file(v, mems) for v in vals]
        base_mem = memory_params(*(MEMORY_LOSO[scene][k] for k in ("memory_w", "memory_density_w", "memory_goal_w")))
    n_val = sum(w.batch.size for w in vals[0]) if memory else vals[0].size
    print(f"{scene}: validation {n_val} x {len(SIGMAS)} noise levels, memory {memory}", flush=True)
    fit = fit_motion(base, cfg, train, vals, MEMORY_FIT if memory else FIT, base_mem=base_mem,
                     log=lambda r: print(scene, {k: round(v, 4) for k, v in r.items()}, flush=True))
    noisy_scene_batch.cache_clear()
    (OUT / "tuning").mkdir(parents=True, exist_ok=True)
    if memory:
        path = OUT / "tuning" / f"motion_memory_{scene}.json"
        mm.params_to_json(fit.params, path)
        path.write_text(json.dumps({"params": json.loads(path.read_text()),
                                    "memory": {k: float(getattr(fit.memory, k)) for k in MEMORY_TUNED}}, indent=1))
    else:
        mm.params_to_json(fit.params, OUT / "tuning" / f"motion_{scene}.json")
    return fit, n_val


def rows_of(scene: str, fit, n_val: int, leaves: list) -> list[dict]:
    hand, best = fit.history[0], next(h for h in fit.history if h["step"] == fit.best_step)
    out = []
    for name, h in (("hand", hand), ("learned", best)):
        row = {"scene": scene, "weights": name, "step": h["step"], "n_val": n_val}
        for i, s in enumerate(SIGMAS):
            row[f"ade_{s:g}"], row[f"fde_{s:g}"] = h[f"val_ade_{i}"], h[f"val_fde_{i}"]
        row["criterion"] = h["criterion"]
        out.append({**row, **{k: h[k] for k in leaves}})
    return out


def report(df: pd.DataFrame, seconds: float, memory: bool) -> list[str]:
    leaves = LEAVES + (MEMORY_LEAVES if memory else [])
    fc = MEMORY_FIT if memory else FIT
    md = ["# pfmap_plus's weights learned by gradient" + (" with the scene memory's weights" if memory else "")
          + " (issue 24, item 3)", "",
          "Written by `experiments/tune_motion.py` (module docstring: the protocol). Per leave-one-out scene S: "
          f"fit on {N_TRAIN} windows per noise level (sigma = {', '.join(f'{s:g}' for s in SIGMAS)} m on every "
          "position) of S's training split (the other four scenes' training files), loss mean ADE + FDE of "
          f"the soft path (tau {fc.tau}), adam lr {fc.lr} on log-scale leaves, minibatches of {fc.batch_size}, "
          f"at most {fc.steps} steps; every {fc.eval_every} steps the hard model on S's whole validation "
          f"split at the same noise levels (scored against the clean positions), criterion ADE + FDE "
          f"over the levels, '{fc.criterion}' (a checkpoint must beat the hand weights at every level), "
          f"stop after {fc.patience} checkpoints without a better one. 'hand' = the "
          "shipped weights (`methods.plus.PLUS_LOSO[S]`, the paper's map weights); 'learned' = the best "
          "checkpoint (= hand when none beat it). p = 12, today's pfmap_plus defaults (adaptive velocity). "
          "Test splits never read. The validation split also chose the checkpoint, so 'learned' is "
          "optimistic here." + (" Memory: every window reads its site's memory built from S's training files "
                                "less its own recording (clean tracks); 'hand' has `MEMORY_LOSO[S]`'s memory weights." if memory
                                else ""), "",
          "## Validation ADE / FDE, hand against learned", "",
          "| scene | step | " + " | ".join(f"hand sigma={s:g}" for s in SIGMAS) + " | "
          + " | ".join(f"learned sigma={s:g}" for s in SIGMAS) + " |", "|---" * (2 + 2 * len(SIGMAS)) + "|"]
    for s in df.scene.unique():
        h, l_ = df[(df.scene == s) & (df.weights == "hand")].iloc[0], df[(df.scene == s) & (df.weights == "learned")].iloc[0]
        cell = lambda r, g: f"{r[f'ade_{g:g}']:.4f}/{r[f'fde_{g:g}']:.4f}"  # noqa: E731
        md.append(f"| {s} | {int(l_.step)} | " + " | ".join(cell(h, g) for g in SIGMAS) + " | "
                  + " | ".join(cell(l_, g) for g in SIGMAS) + " |")
    avg = df.groupby("weights")[[f"{m}_{g:g}" for g in SIGMAS for m in ("ade", "fde")]].mean()
    md.append("| average | | " + " | ".join(f"{avg.loc['hand', f'ade_{g:g}']:.4f}/{avg.loc['hand', f'fde_{g:g}']:.4f}"
                                              for g in SIGMAS) + " | "
              + " | ".join(f"{avg.loc['learned', f'ade_{g:g}']:.4f}/{avg.loc['learned', f'fde_{g:g}']:.4f}"
                           for g in SIGMAS) + " |")
    md += ["", "Learned minus hand (negative: learned better), ADE / FDE, and scenes where learned is worse "
           "(ADE + FDE higher by more than 1e-4):", "", "| sigma | average ADE | average FDE | scenes worse |",
           "|---|---|---|---|"]
    verdict = []
    for g in SIGMAS:
        h = df[df.weights == "hand"].set_index("scene")
        l_ = df[df.weights == "learned"].set_index("scene")
        d_ade, d_fde = l_[f"ade_{g:g}"] - h[f"ade_{g:g}"], l_[f"fde_{g:g}"] - h[f"fde_{g:g}"]
        worse = [s for s in h.index if d_ade[s] + d_fde[s] > 1e-4]
        better_avg = d_ade.mean() + d_fde.mean() < -1e-4
        verdict.append(better_avg and len(worse) <= len(h) // 2)
        md.append(f"| {g:g} | {d_ade.mean():+.4f} | {d_fde.mean():+.4f} | {len(worse)} of {len(h)}"
                  f"{' (' + ', '.join(worse) + ')' if worse else ''} |")
    wins = all(verdict)
    md += ["", f"Learned weights win on validation (better average ADE + FDE at every noise level, and worse on "
           f"at most half the scenes): **{'yes' if wins else 'no'}**.", "",
           "## Fitted weights per leave-one-out scene (hand -> learned)", "",
           "| scene | " + " | ".join(leaves) + " |", "|---" * (1 + len(leaves)) + "|"]
    for s in df.scene.unique():
        h, l_ = df[(df.scene == s) & (df.weights == "hand")].iloc[0], df[(df.scene == s) & (df.weights == "learned")].iloc[0]
        md.append(f"| {s} | " + " | ".join(f"{h[k]:.4g} -> {l_[k]:.4g}" for k in leaves) + " |")
    stem = "motion_tuning_memory" if memory else "motion_tuning"
    js = "tuning/motion_memory_<scene>.json" if memory else "tuning/motion_<scene>.json"
    md += ["", f"The fit's trajectory (every checkpoint, soft training loss, validation per noise level, leaves) is "
           f"`{stem}_steps.csv`; the learned weights are `{js}` (`pfmap evaluate --methods pfmap_plus --params FILE` "
           "for that scene only: the file was fitted without that scene" + ("; the memory weights are its "
                                                                              "`memory` entry" if memory else "")
           + ").", "", f"Generated in {seconds:.0f} s (wall, shared 2-core CPU)."]
    return md


def compare() -> list[str]:
    """The memory fit against the fits without memory, from the two CSVs (``--compare``)."""
    plain, mem = pd.read_csv(OUT / "motion_tuning.csv"), pd.read_csv(OUT / "motion_tuning_memory.csv")
    md = ["", "## Against the model without memory (`--compare`: from motion_tuning.csv and this file's csv)", "",
          "Validation ADE/FDE per noise level. 'memory hand' is `MEMORY_LOSO`'s row applied to every validation file "
          "that has a site memory (its selection scored only the scene's own-site files, with noisy memories), so "
          "it is not the selection's own figure.", "",
          "| scene | sigma | no memory, hand | no memory, learned | memory, hand | memory, learned |",
          "|---|---|---|---|---|---|"]
    for s in mem.scene.unique():
        rows = [plain[(plain.scene == s) & (plain.weights == "hand")], plain[(plain.scene == s) & (plain.weights == "learned")],
                mem[(mem.scene == s) & (mem.weights == "hand")], mem[(mem.scene == s) & (mem.weights == "learned")]]
        for g in SIGMAS:
            md.append(f"| {s} | {g:g} | " + " | ".join(
                f"{r.iloc[0][f'ade_{g:g}']:.4f}/{r.iloc[0][f'fde_{g:g}']:.4f}" if len(r) else "-" for r in rows) + " |")
    return md


def main():
    args = sys.argv[1:]
    if args == ["--compare"]:
        path = OUT / "motion_tuning_memory.md"
        text = path.read_text().split("\n## Against the model without memory")[0].rstrip("\n")
        path.write_text(text + "\n" + "\n".join(compare()) + "\n")
        print("\n".join(compare()))
        return
    memory = "--memory" in args
    scenes = [a for a in args if a != "--memory"] or list(MEMORY_SCENES if memory else SCENES)
    t0 = time.perf_counter()
    rows, steps = [], []
    for s in scenes:
        fit, n_val = fit_scene(s, memory)
        rows += rows_of(s, fit, n_val, LEAVES + (MEMORY_LEAVES if memory else []))
        steps += [{"scene": s, **h} for h in fit.history]
    df, st = pd.DataFrame(rows), pd.DataFrame(steps)
    stem = "motion_tuning_memory" if memory else "motion_tuning"
    df.to_csv(OUT / f"{stem}.csv", index=False, float_format="%.5f")
    st.to_csv(OUT / f"{stem}_steps.csv", index=False, float_format="%.5f")
    md = report(df, time.perf_counter() - t0, memory)
    (OUT / f"{stem}.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
