"""Fit pfmap_plus's continuous parameters with optax through the soft path, and ask whether
the fit beats the grid's choice (results/motion_tuning.md, motion_tuning.csv).

For each benchmark scene S given (default: zara1): fit on S's TRAINING split (the other
sequences' training files; a fixed-stride subsample of ``N_TRAIN`` windows, minibatches of
``BATCH``), loss = mean ADE + FDE of ``tune.motion.soft_predict_one`` (tau 0.01), adam with
lr ``LR`` and gradient clipping, ``STEPS`` steps, starting from S's grid choice
(``methods.plus.PLUS_LOSO``). Every ``EVAL_EVERY`` steps the HARD model is scored on S's
validation split (every 2nd window, the samples ``select_motion.py`` chose on); the
checkpoint with the best validation ADE + FDE is the fit's result. Tuned leaves:
``tune.motion.TUNED`` and ``MAP_TUNED`` (speed model, group term, goal weight, map weights).
Test splits are never read. The fitted values are written to
``results/tuning/motion_<scene>.json`` (``pfmap evaluate --methods pfmap_plus --params ...``).

Run: ``nice python experiments/tune_motion.py [scene ...]``.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from pfmap_jax.models import plus as mm
from pfmap_jax.data.windows import WindowConfig, scene_batch
from pfmap_jax.harness.metrics import summarize
from pfmap_jax.methods import Context
from pfmap_jax.methods.plus import PLUS_LOSO, plus_config
from pfmap_jax.tune import motion as tm
from pfmap_jax.types import query_arrays

OUT = Path(__file__).resolve().parents[1] / "results"
P, N_TRAIN, BATCH, LR, STEPS, EVAL_EVERY, STRIDE, SEED = 12, 2048, 64, 0.03, 40, 10, 2, 0


def val_score(model: mm.MotionModel, batch) -> tuple[float, float]:
    """Hard ADE/FDE (agent frame on both sides: distances do not change)."""
    m = summarize(model.forecast_local(batch).traj, batch.fut)
    return m["ade"], m["fde"]


def fit_scene(scene: str) -> tuple[list[dict], dict]:
    window = WindowConfig(pred_len=P)
    cfg = plus_config(Context(window=window, scene=scene), {})
    base = mm.motion_params(**PLUS_LOSO[scene])
    train = scene_batch(scene, "train", window)
    train = train.take(np.arange(0, train.size, max(1, train.size // N_TRAIN))[:N_TRAIN])
    val = scene_batch(scene, "val", window)
    val = val.take(np.arange(0, val.size, STRIDE))
    q_all, fut_all = query_arrays(train), jnp.asarray(train.fut, jnp.float32)
    opt, step = tm.make_motion_step(cfg, LR)
    raw = tm.unconstrain(base)
    state = opt.init(raw)
    rng = np.random.default_rng(SEED)
    hist, t0, loss = [], time.perf_counter(), float("nan")
    for it in range(STEPS + 1):
        if it % EVAL_EVERY == 0:
            params = tm.constrain(raw, base)
            ade, fde = val_score(mm.MotionModel(params, cfg), val)
            hist.append({"scene": scene, "step": it, "train_soft_loss": loss, "val_ade": ade, "val_fde": fde,
                         **{k: float(getattr(params, k)) for k in tm.TUNED},
                         **{"map." + k: float(getattr(params.map, k)) for k in tm.MAP_TUNED},
                         "seconds": time.perf_counter() - t0})
            print(hist[-1], flush=True)
            if ade + fde <= min(h["val_ade"] + h["val_fde"] for h in hist):
                best = params
        if it == STEPS:
            break
        idx = rng.choice(train.size, BATCH, replace=False)
        q = jax.tree_util.tree_map(lambda x: x[idx], q_all)
        raw, state, l, finite = step(raw, state, base, q, fut_all[idx], jnp.asarray(tm.SOFT_TAU))
        loss = float(l)
        if not bool(finite):
            print(f"{scene} step {it}: non-finite gradient, update skipped", flush=True)
    (OUT / "tuning").mkdir(parents=True, exist_ok=True)
    mm.params_to_json(best, OUT / "tuning" / f"motion_{scene}.json")
    return hist, best


def main():
    scenes = sys.argv[1:] or ["zara1"]
    t0 = time.perf_counter()
    rows = []
    md = ["# Fitting pfmap_plus with optax through the soft path (issue 11, item 3)", "",
          f"Written by `experiments/tune_motion.py`. Fit on the scene's training split ({N_TRAIN} windows by "
          f"stride, minibatches of {BATCH}, adam lr {LR}, gradient norm clipped at 1, {STEPS} steps, soft "
          f"tau {tm.SOFT_TAU}), from the grid's choice; hard model scored on the validation split (every "
          f"{STRIDE}nd window) every {EVAL_EVERY} steps. Tuned: {', '.join(tm.TUNED)}, map "
          f"{', '.join(tm.MAP_TUNED)}. Test splits never read.", "",
          "| scene | grid choice val ADE/FDE | best fitted val ADE/FDE (step) | beats the grid? |", "|---|---|---|---|"]
    for s in scenes:
        hist, _ = fit_scene(s)
        rows += hist
        g = hist[0]
        b = min(hist, key=lambda h: h["val_ade"] + h["val_fde"])
        beats = b["val_ade"] + b["val_fde"] < g["val_ade"] + g["val_fde"] - 1e-4
        md.append(f"| {s} | {g['val_ade']:.4f}/{g['val_fde']:.4f} | {b['val_ade']:.4f}/{b['val_fde']:.4f} "
                  f"(step {b['step']}) | {'yes' if beats else 'no'} |")
    df = pd.DataFrame(rows)
    df.to_csv(OUT / "motion_tuning.csv", index=False, float_format="%.5f")
    md += ["", "Trajectory of the fit (validation every " f"{EVAL_EVERY} steps; values after the step):", "",
           "| scene | step | soft train loss | val ADE/FDE | " + " | ".join(tm.TUNED) + " | "
           + " | ".join(tm.MAP_TUNED) + " |", "|---" * (4 + len(tm.TUNED) + len(tm.MAP_TUNED)) + "|"]
    for h in rows:
        md.append(f"| {h['scene']} | {h['step']} | {h['train_soft_loss']:.4f} | {h['val_ade']:.4f}/{h['val_fde']:.4f} | "
                  + " | ".join(f"{h[k]:.4g}" for k in tm.TUNED) + " | "
                  + " | ".join(f"{h['map.' + k]:.4g}" for k in tm.MAP_TUNED) + " |")
    md += ["", f"Generated in {time.perf_counter() - t0:.0f} s (wall, shared 2-core CPU). The shipped values stay "
           "the grid's (`results/motion_selection.md`) unless a fit beats them on validation."]
    (OUT / "motion_tuning.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
