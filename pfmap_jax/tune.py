"""Gradient-based tuning of the map weights with optax (issue 5).

The paper fixes its weights by hand and names that as its weakness; here every one of
them is a leaf of ``MapParams`` and is fitted by gradient descent through a
differentiable relaxation of the whole per-query predictor.

Relaxation (``predict_one_soft``)
---------------------------------
The same stages as ``model.predict_one`` -- personality, eq. 14 destination,
``build_map`` -- with ``soft_path.soft_path_predict`` (soft Bellman-Ford + expected
Boltzmann walk, temperature ``tau``) in place of the hard shortest path. The destination
is smooth in ``dest_w``; the map is linear in ``w0``, ``cand_w``, ``nbr_scale``, ``mu``,
``nu``, ``eta`` and smooth in ``nbr_decay``; the path is smooth in the map and in
``cost_scale``. The indicator terms (phi_l, phi_v, phi_dmin) have zero gradient with
respect to their thresholds (personality, destination) but a real one with respect to
their values mu, nu, eta. As ``tau -> 0`` the soft prediction tends to the hard one
(tested on real queries).

Reparametrisation (``constrain`` / ``unconstrain``)
---------------------------------------------------
The optimiser works on ``RawParams`` (same fields, unconstrained reals)::

    w0         = W0_UNIT * raw          (signed; W0_UNIT = 5, so the paper's 5 is raw 1)
    cand_w     = exp(raw)    > 0        nbr_scale = exp(raw) > 0
    dest_w     = exp(raw)    > 0        cost_scale = exp(raw) > 0
    mu, nu     = exp(raw)    > 0        eta = -exp(raw) < 0   (the paper's signs)
    nbr_decay  = sigmoid(raw) in (0, 1)

Log-parametrising the positive weights makes an Adam step a *relative* change of the
same size for every leaf (the paper's weights range from 0.1 to 30). A zero weight (an
ablation) has no log: ``unconstrain`` clips positive weights at ``POS_FLOOR`` (1e-8).
Eq. 14 is normalised by default, so the overall scale of ``dest_w`` is a gauge freedom
(gradients are orthogonal to it); it does no harm.

Data (``fit``; host-side)
-------------------------
Training queries are windows of the scene's TRAINING split (subsampled); their
candidates come from the training database with the query's own data left out
(``exclude``): ``"file"`` (default) matches each query against the structures of the
*other* training files only -- the condition of the test, where the test scene never
joins the database, so the tuned weights learn how far to trust candidates of test-time
quality (same-file matches include the agent's own overlapping windows and its group
mates', which are near copies of its future); ``"structure"`` drops only the query's own
structure (match k + 1, drop the entry with the same (scene, start_frame, agent_id)).
Candidates do not depend on the tuned weights, so they are computed once. Early stopping
uses the scene's VALIDATION split (hard predictions with the current weights), every
``eval_every`` steps including step 0 (the paper's weights), keeping the best. Validation
candidates come from the training database under the same ``exclude`` rule: with
"file", a query of ``students001_val`` is not matched against ``students001_train``
(the same sequence, minutes apart), so validation sees candidates of test-time quality
too; with "structure" the validation structures are not in the database anyway. The test
split is never read.

``scene`` may be a tuple of scenes (``POOLED`` = all five): the union of their training
files, validated on the union of their validation files. Note that the union of the five
training splits holds the training portion of every sequence, i.e. part of each test
file (``biwi_eth_train.txt`` is a part of ``all/biwi_eth.txt``): pooled weights are not
leakage-free for any test scene (reported as such).
"""
from __future__ import annotations

import dataclasses
import functools
import importlib
import time
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from . import io as _io
from . import matching, similarity
from .database import Database, build_database, from_batch
from .methods_sim import matcher_for
from .model import ModelConfig, predict_chunk, query_arrays, query_map
from .params import MapConfig, MapParams, default_params
from .path.soft import SoftPathResult, soft_path_predict
from .threads import pad_rows
from .types import Batch
from .windows import WindowConfig, concat, load_file

W0_UNIT = 5.0
POS_FLOOR = 1e-8
SOFT_STEPS = 64  # soft Bellman-Ford sweeps and walk steps (paths of up to 64 cells)
DEFAULT_TAU = 0.05
POOLED = tuple(_io.SCENES)
# the module, not the package's re-exported ``evaluate`` function (looked up at call time,
# so a test can patch ``scene_batch`` there)
_evaluate = importlib.import_module("pfmap_jax.evaluate")


# --------------------------------------------------------------------------- params


class RawParams(NamedTuple):
    """Unconstrained counterpart of ``MapParams`` (same fields and shapes); see module doc."""

    w0: jax.Array  # []
    cand_w: jax.Array  # [K_MAX]
    nbr_scale: jax.Array  # []
    nbr_decay: jax.Array  # []
    dest_w: jax.Array  # [K_MAX + 1]
    mu: jax.Array  # []
    nu: jax.Array  # []
    eta: jax.Array  # []
    cost_scale: jax.Array  # []


_POSITIVE = ("cand_w", "nbr_scale", "dest_w", "mu", "nu", "cost_scale")


def constrain(raw: RawParams) -> MapParams:
    """Raw (unconstrained) leaves -> the model's ``MapParams`` (signs and ranges enforced)."""
    out = {name: jnp.exp(getattr(raw, name)) for name in _POSITIVE}
    out["w0"] = W0_UNIT * raw.w0
    out["eta"] = -jnp.exp(raw.eta)
    out["nbr_decay"] = jax.nn.sigmoid(raw.nbr_decay)
    return MapParams(**out)


def unconstrain(params: MapParams) -> RawParams:
    """Inverse of ``constrain``; positive leaves are clipped at ``POS_FLOOR`` first."""
    out = {name: jnp.log(jnp.maximum(getattr(params, name), POS_FLOOR)) for name in _POSITIVE}
    out["w0"] = params.w0 / W0_UNIT
    out["eta"] = jnp.log(jnp.maximum(-params.eta, POS_FLOOR))
    d = jnp.clip(params.nbr_decay, POS_FLOOR, 1.0 - 1e-7)
    out["nbr_decay"] = jnp.log(d) - jnp.log1p(-d)
    return RawParams(**out)


# --------------------------------------------------------------------------- relaxation


def predict_one_soft(
    params: MapParams,
    cfg: ModelConfig,
    q: dict,
    cand,
    cand_mask,
    tau,
    *,
    n_iter: int = SOFT_STEPS,
    n_steps: int = SOFT_STEPS,
) -> SoftPathResult:
    """Differentiable ``model.predict_one``. q: one query's arrays (``query_arrays`` without
    B), cand [k, p, 2], cand_mask [k], tau []. -> SoftPathResult(traj [p, 2], value, arrived)."""
    mcfg = cfg.map
    dest, fm = query_map(params, mcfg, q, cand, cand_mask)
    return soft_path_predict(
        fm.weights, fm.passable, q["obs"][-1], dest, mcfg.grid, mcfg.horizon, params.cost_scale, tau,
        temperature=cfg.cost_temperature, floor=cfg.cost_floor, n_iter=n_iter, n_steps=n_steps,
    )


def _check_supported(cfg: ModelConfig) -> None:
    """The relaxation mirrors the paper's path and raw candidates only."""
    if getattr(cfg, "path_smoothing", "none") != "none" or getattr(cfg, "cand_speed_match", False):
        raise ValueError("tuning relaxes the plain shortest path on raw candidates: "
                         "use path_smoothing='none' and cand_speed_match=False")


class TuneBatch(NamedTuple):
    """A (mini)batch of training queries; every leaf has a leading [B]."""

    q: dict  # query_arrays fields, [B, ...]
    cand: jax.Array  # [B, k, p, 2]
    cand_mask: jax.Array  # [B, k] bool
    fut: jax.Array  # [B, p, 2] true future, agent frame

    def take(self, idx) -> "TuneBatch":
        return jax.tree.map(lambda a: a[idx], self)

    @property
    def size(self) -> int:
        return int(self.fut.shape[0])


def _safe_norm(x):
    return jnp.sqrt(jnp.sum(x * x, axis=-1) + 1e-12)


def make_loss(cfg: ModelConfig, tau=DEFAULT_TAU, *, fde_weight: float = 0.0,
              n_iter: int = SOFT_STEPS, n_steps: int = SOFT_STEPS) -> Callable:
    """Pure loss ``loss(raw, batch: TuneBatch) -> []``: mean over queries of
    ADE + fde_weight * FDE of the soft predictions against the true futures (agent frame)."""

    def loss(raw: RawParams, batch: TuneBatch):
        params = constrain(raw)
        res = jax.vmap(
            lambda qq, c, m: predict_one_soft(params, cfg, qq, c, m, tau, n_iter=n_iter, n_steps=n_steps)
        )(batch.q, batch.cand, batch.cand_mask)
        err = _safe_norm(res.traj - batch.fut)  # [B, p]
        return jnp.mean(err.mean(axis=-1) + fde_weight * err[:, -1])

    return loss


@functools.lru_cache(maxsize=16)
def make_optimizer(lr: float) -> optax.GradientTransformation:
    """Adam with step ``lr`` in raw units (cached, so that equal settings share one
    compiled ``make_step``)."""
    return optax.adam(lr)


@functools.lru_cache(maxsize=16)
def make_step(cfg: ModelConfig, optimizer: optax.GradientTransformation, tau=DEFAULT_TAU, *,
              fde_weight: float = 0.0, n_iter: int = SOFT_STEPS, n_steps: int = SOFT_STEPS,
              frozen: tuple = ()) -> Callable:
    """Pure jitted step ``step(raw, opt_state, batch) -> (raw, opt_state, loss)``.

    ``frozen``: names of leaves whose gradient is zeroed (kept at their initial value).
    Initialise with ``opt_state = optimizer.init(raw)``. Memoised on its (hashable)
    arguments: fits with equal settings reuse one compiled step.
    """
    loss = make_loss(cfg, tau, fde_weight=fde_weight, n_iter=n_iter, n_steps=n_steps)
    unknown = set(frozen) - set(RawParams._fields)
    if unknown:
        raise ValueError(f"unknown leaves {sorted(unknown)}; known: {RawParams._fields}")
    keep = RawParams(*(0.0 if name in frozen else 1.0 for name in RawParams._fields))

    @jax.jit
    def step(raw: RawParams, opt_state, batch: TuneBatch):
        value, grads = jax.value_and_grad(loss)(raw, batch)
        grads = jax.tree.map(lambda g, k: g * k, grads, keep)
        updates, opt_state = optimizer.update(grads, opt_state, raw)
        return optax.apply_updates(raw, updates), opt_state, value

    return step


# --------------------------------------------------------------------------- hard check


def hard_predict(params: MapParams, cfg: ModelConfig, data: TuneBatch, chunk: int = 256) -> np.ndarray:
    """Hard (``model.predict_chunk``) agent-frame predictions [B, p, 2] of a TuneBatch;
    non-finite rows fall back to constant velocity, as ``PFMap.predict_local`` does."""
    B = data.size
    chunk = max(1, min(chunk, B))
    outs = []
    for lo in range(0, B, chunk):
        hi = min(B, lo + chunk)
        part = pad_rows(data.take(slice(lo, hi)), chunk)
        pred = predict_chunk(params, cfg, part.q, part.cand, part.cand_mask)
        outs.append(np.asarray(pred.traj)[: hi - lo])
    traj = np.concatenate(outs)
    bad = ~np.isfinite(traj).all(axis=(1, 2))
    if bad.any():
        obs = np.asarray(data.q["obs"])[bad]
        vel = obs[:, -1] - obs[:, -2]
        traj[bad] = obs[:, -1:] + vel[:, None] * np.arange(1, traj.shape[1] + 1)[None, :, None]
    return traj


def ade_fde(pred, fut) -> tuple[float, float]:
    e = np.linalg.norm(np.asarray(pred, float) - np.asarray(fut, float), axis=-1)
    return float(e.mean()), float(e[:, -1].mean())


# --------------------------------------------------------------------------- data (host)


_LOO: dict = {}


def _without_file(db: Database, stem: str):
    """(rows of ``db`` not from sequence ``stem``, their matcher); cached per database."""
    key = (id(db.descriptor), str(stem))
    hit = _LOO.get(key)
    if hit is None or hit[0] is not db.descriptor:
        rows = np.flatnonzero(db.scene != stem)
        m = matching.build_matcher(jnp.asarray(db.descriptor[rows]), min(28, rows.size)) if rows.size else None
        hit = _LOO[key] = (db.descriptor, rows, m)
    return hit[1], hit[2]


def loo_candidates(batch: Batch, db: Database, k: int, *, exclude: str = "file", mode: str = "fast"):
    """Candidates of training queries with their own data left out (host-side).

    batch: queries (training windows, or validation windows of the same sequences).
    Returns (cand [B, k, p, 2] agent frames, zeros where masked; cand_mask [B, k];
    idx [B, k] rows of ``db``, -1 where masked). ``exclude``: "file" or "structure"
    (module doc).
    """
    if exclude not in ("file", "structure"):
        raise ValueError(f"exclude must be 'file' or 'structure', not {exclude!r}")
    B, p = batch.size, batch.fut.shape[1]
    if db.fut.shape[1] != p:
        raise ValueError(f"database horizon {db.fut.shape[1]} differs from the queries' {p}")
    idx = np.full((B, k), -1, np.int64)
    desc = np.asarray(similarity.batch_descriptors(batch), np.float32) if B else None
    if exclude == "file":
        for stem in np.unique(batch.scene):
            qrows = np.flatnonzero(batch.scene == stem)
            rows, m = _without_file(db, stem)
            if rows.size == 0:
                continue
            r = np.asarray(matching.match(m, desc[qrows], k, mode).idx)  # rows of the sub-database
            idx[qrows] = np.where(r >= 0, rows[np.maximum(r, 0)], -1)
    elif B:
        r = np.asarray(matching.match(matcher_for(db), desc, k + 1, mode).idx)
        safe = np.maximum(r, 0)
        self_ = ((db.scene[safe] == batch.scene[:, None]) & (db.start_frame[safe] == batch.start_frame[:, None])
                 & (db.agent_id[safe] == batch.agent_id[:, None]))
        keep = (r >= 0) & ~self_
        order = np.argsort(~keep, axis=1, kind="stable")[:, :k]  # kept entries first, in rank order
        idx = np.where(np.take_along_axis(keep, order, axis=1), np.take_along_axis(r, order, axis=1), -1)
    mask = idx >= 0
    cand = np.where(mask[..., None, None], db.fut[np.maximum(idx, 0)], 0.0).astype(np.float32)
    return cand, mask, idx


def _to_tune(batch: Batch, cand, cand_mask) -> TuneBatch:
    return TuneBatch(
        q=query_arrays(batch),
        cand=jnp.asarray(cand, jnp.float32),
        cand_mask=jnp.asarray(cand_mask, bool),
        fut=jnp.asarray(batch.fut, jnp.float32),
    )


def _subsample(batch: Batch, n: int | None, rng) -> Batch:
    if n is None or n >= batch.size:
        return batch
    return batch.take(np.sort(rng.choice(batch.size, n, replace=False)))


def _scenes(scene) -> tuple:
    scenes = (scene,) if isinstance(scene, str) else tuple(scene)
    for s in scenes:
        if s not in _io.SCENES:
            raise _io.DataError(f"unknown scene {s!r}; choose from {', '.join(_io.SCENES)}")
    return scenes


def _part(scenes: tuple, part: str, window: WindowConfig) -> Batch:
    """Windows of one split ('train' or 'val', never 'test') of one scene or a union."""
    if part not in ("train", "val"):
        raise ValueError(f"tuning reads 'train' and 'val' only, not {part!r}")
    if len(scenes) == 1:
        return _evaluate.scene_batch(scenes[0], part, window)
    files = sorted({str(p) for s in scenes for p in _io.split_files(s, part)})
    return concat([load_file(p, window) for p in files])


def _database(scenes: tuple, window: WindowConfig, train: Batch) -> Database:
    if len(scenes) == 1:
        return build_database(scenes[0], window)  # the model's own database (cached)
    return from_batch(train)


def prepare(scene, cfg: ModelConfig, *, n_train: int | None = 2000, n_val: int | None = 1000,
            exclude: str = "file", seed: int = 0) -> tuple[TuneBatch, TuneBatch]:
    """(train, val) TuneBatches of a scene (or tuple of scenes): subsampled, candidates
    precomputed from the training database under ``exclude``. Never reads 'test'."""
    scenes = _scenes(scene)
    window = WindowConfig(pred_len=cfg.map.horizon)
    rng = np.random.default_rng(seed)
    k = cfg.map.n_candidates
    train_all = _part(scenes, "train", window)
    db = _database(scenes, window, train_all)
    tr = _subsample(train_all, n_train, rng)
    cand, mask, _ = loo_candidates(tr, db, k, exclude=exclude, mode=cfg.match_mode)
    va = _subsample(_part(scenes, "val", window), n_val, rng)
    vc, vm, _ = loo_candidates(va, db, k, exclude=exclude, mode=cfg.match_mode)
    return _to_tune(tr, cand, mask), _to_tune(va, vc, vm)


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
        """JSON-ready dict: "params" (readable by ``model.params_from_json``) and "meta"."""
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
    from tqdm.auto import tqdm

    t0 = time.perf_counter()
    scenes = _scenes(scene)
    if steps is not None:
        tcfg = dataclasses.replace(tcfg, steps=int(steps))
    cfg = ModelConfig(map=MapConfig(horizon=horizon)) if cfg is None else cfg
    if cfg.map.horizon != horizon:
        raise ValueError(f"cfg.map.horizon {cfg.map.horizon} != horizon {horizon}")
    train, val = data if data is not None else prepare(
        scenes, cfg, n_train=tcfg.n_train, n_val=tcfg.n_val, exclude=tcfg.exclude, seed=tcfg.seed)
    t_data = time.perf_counter() - t0

    init = default_params() if init is None else init
    raw = unconstrain(init)
    _check_supported(cfg)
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
