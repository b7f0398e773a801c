"""The tuning loop: ``fit`` the map weights on a scene's training split with optax.

Early stopping uses the scene's VALIDATION split (hard predictions with the current
weights, ``hard_predict``), every ``eval_every`` steps including step 0 (the paper's
weights), keeping the best. The data and its leave-one-out candidates come from
``tune.batches``; the loss and the step from ``tune.loss``. Never reads the test split.
"""
from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
from tqdm.auto import tqdm

from pfmap_jax.errors import DataError, check_choice
from pfmap_jax.models.common import cvm_fallback
from pfmap_jax.models.pfmap import ModelConfig, predict_chunk
from pfmap_jax.params import MapConfig, MapParams, default_params
from pfmap_jax.threads import pad_rows
from pfmap_jax.tune.batches import EXCLUDE_RULES, TuneBatch, prepare, scene_tuple
from pfmap_jax.tune.loss import (DEFAULT_TAU, SOFT_STEPS, RawParams, check_supported, constrain, make_optimizer,
                                  make_step, unconstrain)


# --------------------------------------------------------------------------- hard check


def hard_predict(params: MapParams, cfg: ModelConfig, data: TuneBatch, chunk: int = 256) -> np.ndarray:
    """Hard (``models.pfmap.predict_chunk``) agent-frame predictions [B, p, 2] of a TuneBatch;
    non-finite rows fall back to constant velocity, as ``PFMap.predict_local`` does."""
    B = data.size
    chunk = max(1, min(chunk, B))
    outs = []
    for lo in range(0, B, chunk):
        hi = min(B, lo + chunk)
        part = pad_rows(data.take(slice(lo, hi)), chunk)
        pred = predict_chunk(params, cfg, part.q, part.cand, part.cand_mask)
        outs.append(np.asarray(pred.traj)[: hi - lo])
    traj, _ = cvm_fallback(np.asarray(data.q.obs), np.concatenate(outs))
    return traj


def ade_fde(pred, fut) -> tuple[float, float]:
    e = np.linalg.norm(np.asarray(pred, float) - np.asarray(fut, float), axis=-1)
    return float(e.mean()), float(e[:, -1].mean())


# --------------------------------------------------------------------------- fit


@dataclasses.dataclass(frozen=True)
class TuneConfig:
    """Optimisation settings of ``fit`` (hashable)."""

    steps: int = 200
    batch_size: int = 64
    lr: float = 0.05
    tau: float = DEFAULT_TAU
    fde_weight: float = 0.0  # loss = ADE + fde_weight * FDE (soft, agent frame)
    eval_every: int = 20  # validation (hard ADE/FDE) every N steps, and at 0 and the end
    patience: int | None = 5  # stop after this many evaluations without improvement (None: never)
    n_train: int | None = 2000
    n_val: int | None = 1000
    exclude: str = "file"
    seed: int = 0
    n_iter: int = SOFT_STEPS
    frozen: tuple = ()

    def __post_init__(self):
        check_choice("exclude", self.exclude, EXCLUDE_RULES)
        for name in ("steps", "batch_size", "eval_every", "n_iter"):
            if getattr(self, name) < 1:
                raise DataError(f"{name} must be >= 1, got {getattr(self, name)}")
        unknown = set(self.frozen) - set(RawParams._fields)
        if unknown:
            raise DataError(f"unknown leaves {sorted(unknown)}; known: {RawParams._fields}")
        for name, least in (("lr", "> 0"), ("tau", "> 0"), ("fde_weight", ">= 0")):
            v = getattr(self, name)
            if not (math.isfinite(v) and (v > 0 if least == "> 0" else v >= 0)):
                raise DataError(f"{name} must be a finite number {least}, got {v}")


@dataclasses.dataclass
class FitResult:
    params: MapParams  # best (validation) constrained weights
    raw: RawParams
    best_step: int
    val_ade: float  # of the best weights (hard predictions)
    val_fde: float
    paper_val_ade: float  # step 0: the initial (paper) weights
    paper_val_fde: float
    history: list  # dicts: step, loss (soft minibatch), and val_ade / val_fde where evaluated
    seconds: float
    steps_run: int
    meta: dict

    def to_json(self) -> dict:
        """JSON-ready dict: "params" (readable by ``models.pfmap.params_from_json``) and "meta"."""
        as_list = lambda t: {k: np.asarray(v).tolist() for k, v in t._asdict().items()}  # noqa: E731
        return {"params": as_list(self.params), "raw": as_list(self.raw), "meta": self.meta,
                "history": self.history}


def fit(scene, horizon: int = 12, steps: int | None = None, *, tcfg: TuneConfig = TuneConfig(),
        cfg: ModelConfig | None = None, init: MapParams | None = None, progress: bool = True,
        data: tuple[TuneBatch, TuneBatch] | None = None) -> FitResult:
    """Tune the weights on ``scene``'s training split, early-stopping on its validation split.

    ``scene``: a scene name or a tuple of them (pooled). ``steps`` overrides ``tcfg.steps``.
    ``data``: precomputed ``prepare`` output (else computed here). Never reads the test split.
    """
    t0 = time.perf_counter()
    scenes = scene_tuple(scene)
    if steps is not None:
        tcfg = dataclasses.replace(tcfg, steps=int(steps))
    cfg = ModelConfig(map=MapConfig(horizon=horizon)) if cfg is None else cfg
    if cfg.map.horizon != horizon:
        raise DataError(f"cfg.map.horizon {cfg.map.horizon} != horizon {horizon}")
    train, val = data if data is not None else prepare(
        scenes, cfg, n_train=tcfg.n_train, n_val=tcfg.n_val, exclude=tcfg.exclude, seed=tcfg.seed)
    t_data = time.perf_counter() - t0

    init = default_params() if init is None else init
    raw = unconstrain(init)
    check_supported(cfg)
    opt = make_optimizer(float(tcfg.lr))
    opt_state = opt.init(raw)
    step = make_step(cfg, opt, float(tcfg.tau), fde_weight=float(tcfg.fde_weight),
                     n_iter=tcfg.n_iter, n_steps=tcfg.n_iter, frozen=tuple(tcfg.frozen))
    rng = np.random.default_rng(tcfg.seed + 1)
    bs = min(tcfg.batch_size, train.size)

    def validate(r):
        return ade_fde(hard_predict(constrain(r), cfg, val), val.fut)

    def score(a, f):
        return a + tcfg.fde_weight * f

    v_ade, v_fde = validate(raw)
    paper = (v_ade, v_fde)
    best = (score(v_ade, v_fde), 0, raw, v_ade, v_fde)
    history = [{"step": 0, "loss": None, "val_ade": v_ade, "val_fde": v_fde}]
    stale, order, pos, done = 0, rng.permutation(train.size), 0, 0
    bar = tqdm(range(1, tcfg.steps + 1), desc=f"tune {'+'.join(scenes)} p={horizon}",
               disable=not progress, leave=False)
    for i in bar:
        if pos + bs > train.size:
            order, pos = rng.permutation(train.size), 0
        idx = order[pos: pos + bs]
        pos += bs
        raw, opt_state, loss = step(raw, opt_state, train.take(idx))
        rec = {"step": i, "loss": float(loss)}
        done = i
        if i % tcfg.eval_every == 0 or i == tcfg.steps:
            v_ade, v_fde = validate(raw)
            rec.update(val_ade=v_ade, val_fde=v_fde)
            if score(v_ade, v_fde) < best[0]:
                best, stale = (score(v_ade, v_fde), i, raw, v_ade, v_fde), 0
            else:
                stale += 1
        history.append(rec)
        bar.set_postfix(loss=f"{rec['loss']:.3f}", val_ade=f"{v_ade:.3f}", val_fde=f"{v_fde:.3f}",
                        best=best[1])
        if tcfg.patience is not None and stale >= tcfg.patience:
            break
    bar.close()
    _, best_step, best_raw, b_ade, b_fde = best
    seconds = time.perf_counter() - t0
    meta = {
        "scene": "+".join(scenes) if len(scenes) > 1 else scenes[0],
        "horizon": horizon,
        "steps": tcfg.steps,
        "steps_run": done,
        "best_step": best_step,
        "val_ade": b_ade,
        "val_fde": b_fde,
        "paper_val_ade": paper[0],
        "paper_val_fde": paper[1],
        "n_train": train.size,
        "n_val": val.size,
        "seconds": seconds,
        "seconds_data": t_data,
        "tune": {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(tcfg).items()},
        "reparametrisation": "w0=5*r; cand_w,nbr_scale,dest_w,mu,nu,cost_scale=exp(r); eta=-exp(r); nbr_decay=sigmoid(r)",
    }
    # best at step 0: hand back the initial weights bit for bit (not a float round trip)
    best_params = init if best_step == 0 else constrain(best_raw)
    return FitResult(best_params, best_raw, best_step, b_ade, b_fde, paper[0], paper[1],
                     history, seconds, done, meta)