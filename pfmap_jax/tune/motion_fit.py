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

Scene memory: windows come as ``Windows`` groups, each with the memory layers its windows
read (None: none; a group is one file or one site, as the caller's leave-one-file-out rule
builds them). With ``base_mem`` (``maps.memory.MemoryParams``) the memory weights are tuned
too (``tune.motion.MEMORY_TUNED``); each minibatch is drawn from one group, chosen with
probability proportional to its size (one group: no draw).
"""
from __future__ import annotations

import dataclasses
import time
from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from pfmap_jax.errors import DataError, check_choice
from pfmap_jax.maps.memory import MemoryInput, MemoryLayers, MemoryParams, device_layers
from pfmap_jax.models.plus import MotionConfig, MotionModel, MotionParams
from pfmap_jax.tune.motion import (MAP_TUNED, MEMORY_TUNED, SOFT_TAU, TUNED, constrain, constrain_memory,
                                   make_motion_step, unconstrain)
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


class Windows(NamedTuple):
    """Windows that read one scene memory: a ``Batch`` and its site's ``MemoryLayers`` (None: no memory)."""

    batch: Batch
    layers: MemoryLayers | None = None


class MotionFit(NamedTuple):
    """Result of ``fit_motion``."""

    params: MotionParams  # the best checkpoint's weights (the start when nothing beat it)
    best_step: int
    history: list  # one dict per checkpoint: step, train_loss, val_ade_<i>, val_fde_<i>, criterion, leaves
    memory: MemoryParams | None = None  # the best checkpoint's memory weights (with ``base_mem``)


def _groups(x) -> list[Windows]:
    """A ``Batch``, a ``Windows`` or a sequence of ``Windows`` -> a list of ``Windows``."""
    if isinstance(x, Windows):
        return [x]
    if isinstance(x, Batch):
        return [Windows(x)]
    return [w if isinstance(w, Windows) else Windows(w) for w in x]


def leaf_values(params: MotionParams, mp: MemoryParams | None = None) -> dict:
    """The tuned leaves of ``params`` as floats (map ones as ``map.<name>``, memory ones as ``memory.<name>``)."""
    out = {**{k: float(getattr(params, k)) for k in TUNED},
           **{"map." + k: float(getattr(params.map, k)) for k in MAP_TUNED}}
    return out if mp is None else {**out, **{"memory." + k: float(getattr(mp, k)) for k in MEMORY_TUNED}}


def hard_scores(params: MotionParams, cfg: MotionConfig, vals, mp: MemoryParams | None = None) -> list:
    """(ADE, FDE) of the hard model against ``fut`` (agent frame) for each entry of ``vals``
    (a ``Batch`` or ``Windows`` groups, pooled over the groups); a group's memory is read
    when it has layers and ``mp`` is given with a weight other than 0 (all 0: the model
    without memory, as ``methods.plus`` runs it)."""
    if mp is not None and not any(float(getattr(mp, k)) for k in MEMORY_TUNED):
        mp = None
    out = []
    for v in vals:
        errs = []
        for w in _groups(v):
            memory = None if (w.layers is None or mp is None) else (w.layers, mp)
            traj = MotionModel(params, cfg, memory=memory).forecast_local(w.batch).traj
            errs.append(np.linalg.norm(traj - np.asarray(w.batch.fut, float), axis=-1))
        e = np.concatenate(errs)
        out.append((float(e.mean()), float(e[:, -1].mean())))
    return out


class _Group(NamedTuple):
    q: object
    fut: jax.Array
    mem: MemoryInput | None  # all rows' frames; the weights are the fit's


def _device_group(w: Windows, base_mem: MemoryParams | None) -> _Group:
    b = w.batch
    mem = None
    if w.layers is not None and base_mem is not None:
        mem = MemoryInput(device_layers(w.layers), base_mem, jnp.asarray(b.origin, jnp.float32),
                          jnp.asarray(b.rotation, jnp.float32))
    return _Group(query_arrays(b), jnp.asarray(b.fut, jnp.float32), mem)


def fit_motion(base: MotionParams, cfg: MotionConfig, train, vals: Sequence, fc: MotionFitConfig = MotionFitConfig(),
               log=None, base_mem: MemoryParams | None = None) -> MotionFit:
    """Fit ``tune.motion``'s leaves from ``base`` (and ``base_mem``'s, when given) on ``train``
    (a ``Batch`` or ``Windows`` groups; minibatches of ``fc.batch_size``), early-stopped on the
    hard model's ADE + FDE over ``vals`` (each a ``Batch`` or ``Windows`` groups; module
    docstring). ``log``: optional callable given each checkpoint's dict."""
    groups = _groups(train)
    sizes = np.array([w.batch.size for w in groups], float)
    if sizes.sum() < fc.batch_size or not vals:
        raise DataError(f"fit_motion needs >= {fc.batch_size} training windows and a validation batch, "
                        f"got {int(sizes.sum())} and {len(vals)}")
    dev = [_device_group(w, base_mem) for w in groups]
    opt, step = make_motion_step(cfg, fc.lr)
    raw = unconstrain(base, base_mem)
    state = opt.init(raw)
    rng = np.random.default_rng(fc.seed)
    tau = jnp.asarray(fc.tau, jnp.float32)
    history, best, best_mp, best_crit, best_step, since, start = [], base, base_mem, np.inf, 0, 0, None
    loss, t0 = float("nan"), time.perf_counter()
    for it in range(fc.steps + 1):
        if it % fc.eval_every == 0 or it == fc.steps:
            params = base if it == 0 else constrain(raw, base)
            mp = base_mem if (it == 0 or base_mem is None) else constrain_memory(raw, base_mem)
            scores = hard_scores(params, cfg, vals, mp)
            errs = np.array([a + f for a, f in scores])
            start = errs if start is None else start
            crit = float(errs.mean() if fc.criterion == "mean" else (errs - start).max())
            row = {"step": it, "train_loss": loss, "criterion": crit, "seconds": time.perf_counter() - t0,
                   **{f"val_ade_{i}": a for i, (a, _) in enumerate(scores)},
                   **{f"val_fde_{i}": f for i, (_, f) in enumerate(scores)}, **leaf_values(params, mp)}
            history.append(row)
            if log is not None:
                log(row)
            if crit < best_crit - 1e-6:
                best, best_mp, best_crit, best_step, since = params, mp, crit, it, 0
            else:
                since += 1
            if since >= fc.patience or it == fc.steps:
                break
        g = dev[0] if len(dev) == 1 else dev[rng.choice(len(dev), p=sizes / sizes.sum())]
        n = int(g.fut.shape[0])
        idx = rng.choice(n, fc.batch_size, replace=n < fc.batch_size)
        q = jax.tree_util.tree_map(lambda x: x[idx], g.q)
        mem = None if g.mem is None else g.mem._replace(origin=g.mem.origin[idx], rotation=g.mem.rotation[idx])
        raw, state, l, finite = step(raw, state, base, q, g.fut[idx], tau, mem)
        loss = float(l) if bool(finite) else float("nan")
    return MotionFit(best, best_step, history, best_mp)
