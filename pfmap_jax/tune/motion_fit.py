"""``fit_motion``: ``pfmap_plus``'s weights (``tune.motion``) fitted with optax on training
windows, early-stopped on validation. Host-side loop.

The loss is ``tune.motion.soft_loss`` (mean ADE + FDE of the soft predictions) on minibatches
drawn from the training windows the caller gives (for example the scene's training split,
clean and with synthetic tracker noise). Every ``eval_every`` steps, step 0 (the starting
weights) included, the HARD model (``models.plus.MotionModel``) scores each validation batch
(for example the validation split clean and with noise) by ADE + FDE; the criterion
(``MotionFitConfig.criterion``) is ``"mean"``, the mean over the batches, or ``"worst"``, the
largest change against the start over the batches (a checkpoint then beats the start only by
being better on every batch). The checkpoint with the lowest criterion is the result (the
start wins ties, so a fit that never helps returns the start).
The loop ends after ``steps`` or after ``patience`` checkpoints without a better one. The
caller chooses which windows are training and which validation; nothing here reads a file.
"""
from __future__ import annotations

import dataclasses
import time
from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from pfmap_jax.errors import DataError, check_choice
from pfmap_jax.models.plus import MotionConfig, MotionModel, MotionParams
from pfmap_jax.tune.motion import MAP_TUNED, SOFT_TAU, TUNED, constrain, make_motion_step, unconstrain
from pfmap_jax.types import Batch, query_arrays

CRITERIA = ("mean", "worst")


@dataclasses.dataclass(frozen=True)
class MotionFitConfig:
    """Optimisation settings of ``fit_motion`` (hashable)."""

    steps: int = 300
    batch_size: int = 128
    lr: float = 0.05  # adam, on the raw leaves (log scale for the positive ones)
    eval_every: int = 25
    patience: int = 4  # checkpoints without a better criterion before stopping
    tau: float = SOFT_TAU
    criterion: str = "mean"  # "mean" or "worst" (module docstring)
    seed: int = 0

    def __post_init__(self):
        for name in ("steps", "batch_size", "eval_every", "patience"):
            if getattr(self, name) < 1:
                raise DataError(f"{name} must be >= 1, got {getattr(self, name)}")
        check_choice("criterion", self.criterion, CRITERIA)
        if not (self.lr > 0 and self.tau > 0):
            raise DataError(f"lr and tau must be > 0, got {self.lr}, {self.tau}")


class MotionFit(NamedTuple):
    """Result of ``fit_motion``."""

    params: MotionParams  # the best checkpoint's weights (the start when nothing beat it)
    best_step: int
    history: list  # one dict per checkpoint: step, train_loss, val_ade_<i>, val_fde_<i>, criterion, leaves


def leaf_values(params: MotionParams) -> dict:
    """The tuned leaves of ``params`` as floats (map ones as ``map.<name>``)."""
    return {**{k: float(getattr(params, k)) for k in TUNED},
            **{"map." + k: float(getattr(params.map, k)) for k in MAP_TUNED}}


def hard_scores(params: MotionParams, cfg: MotionConfig, batches: Sequence[Batch]) -> list[tuple[float, float]]:
    """(ADE, FDE) of the hard model on each batch against its ``fut`` (agent frame)."""
    model = MotionModel(params, cfg)
    out = []
    for b in batches:
        e = np.linalg.norm(model.forecast_local(b).traj - np.asarray(b.fut, float), axis=-1)
        out.append((float(e.mean()), float(e[:, -1].mean())))
    return out


def fit_motion(base: MotionParams, cfg: MotionConfig, train: Batch, vals: Sequence[Batch],
               fc: MotionFitConfig = MotionFitConfig(), log=None) -> MotionFit:
    """Fit ``tune.motion``'s leaves from ``base`` on ``train`` (minibatches of
    ``fc.batch_size``), early-stopped on the hard model's mean ADE + FDE over ``vals``.
    ``log``: optional callable given each checkpoint's dict."""
    if train.size < fc.batch_size or not vals:
        raise DataError(f"fit_motion needs >= {fc.batch_size} training windows and a validation batch, "
                        f"got {train.size} and {len(vals)}")
    q_all, fut_all = query_arrays(train), jnp.asarray(train.fut, jnp.float32)
    opt, step = make_motion_step(cfg, fc.lr)
    raw = unconstrain(base)
    state = opt.init(raw)
    rng = np.random.default_rng(fc.seed)
    tau = jnp.asarray(fc.tau, jnp.float32)
    history, best, best_crit, best_step, since, start = [], base, np.inf, 0, 0, None
    loss, t0 = float("nan"), time.perf_counter()
    for it in range(fc.steps + 1):
        if it % fc.eval_every == 0 or it == fc.steps:
            params = base if it == 0 else constrain(raw, base)
            scores = hard_scores(params, cfg, vals)
            errs = np.array([a + f for a, f in scores])
            start = errs if start is None else start
            crit = float(errs.mean() if fc.criterion == "mean" else (errs - start).max())
            row = {"step": it, "train_loss": loss, "criterion": crit, "seconds": time.perf_counter() - t0,
                   **{f"val_ade_{i}": a for i, (a, _) in enumerate(scores)},
                   **{f"val_fde_{i}": f for i, (_, f) in enumerate(scores)}, **leaf_values(params)}
            history.append(row)
            if log is not None:
                log(row)
            if crit < best_crit - 1e-6:
                best, best_crit, best_step, since = params, crit, it, 0
            else:
                since += 1
            if since >= fc.patience or it == fc.steps:
                break
        idx = rng.choice(train.size, fc.batch_size, replace=False)
        q = jax.tree_util.tree_map(lambda x: x[idx], q_all)
        raw, state, l, finite = step(raw, state, base, q, fut_all[idx], tau)
        loss = float(l) if bool(finite) else float("nan")
    return MotionFit(best, best_step, history)
