"""The full model: matching -> personality -> destination -> feature map -> shortest path.

``PFMap`` binds a crowd database and its matcher (host-side, built once per scene) to the
jitted, vmapped per-query stages (``predict_chunk``). ``forecast_local`` returns
agent-frame trajectories with the ``Diagnostics`` a user needs to trust them (unreached
destinations, destinations outside the grid, non-finite fallbacks, structures scored).

Ablations switch map terms off by name (``MapConfig.terms``); see ``maps.query``.
"""
from __future__ import annotations

import dataclasses
import functools
import json
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pfmap_jax.errors import DataError, check_choice
from pfmap_jax.maps.batch import batch_query_map
from pfmap_jax.maps.feature_map import FeatureMap
from pfmap_jax.maps.query import query_map
from pfmap_jax.matching.candidates import candidates as match_candidates
from pfmap_jax.matching.index import MATCH_MODES
from pfmap_jax.params import MapConfig, MapParams, default_params
from pfmap_jax.path.batch_shortcut import batch_shortcut_paths
from pfmap_jax.path.batch_walk import batch_paths
from pfmap_jax.path.cost import DEFAULT_FLOOR, DEFAULT_TEMPERATURE, cell_cost
from pfmap_jax.path.relax import distance_to_target
from pfmap_jax.path.smoothing import shortcut_walk
from pfmap_jax.path.solve import shortest_path_predict, solve_path
from pfmap_jax.threads import map_chunks
from pfmap_jax.types import Batch, Database, Query, query_arrays

PATH_SMOOTHINGS = ("none", "shortcut")


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """Static configuration of the full model (hashable; a jit static argument).

    Every option is checked when the configuration is made (one-line ``DataError``).
    """

    map: MapConfig = MapConfig()
    match_mode: str = "fast"  # "fast" (representatives + range search) or "exact"
    chunk: int = 1024  # queries per jitted call (the last chunk is padded)
    cost_temperature: float = DEFAULT_TEMPERATURE
    cost_floor: float = DEFAULT_FLOOR
    # Deviation (measured in results/): rescale each candidate future by the query's
    # recent speed over the candidate's first-step speed, so that a well-shaped match at
    # another walking speed still points at a reachable destination. Off in the paper.
    cand_speed_match: bool = False
    # Deviation (measured): "shortcut" replaces runs of the 8-connected path by straight
    # segments that cost no more on the same map (path/smoothing.py); "none" is the paper's path.
    path_smoothing: str = "none"
    # Deviation (measured): candidates as the query's constant-velocity future plus each
    # match's deviation from its own constant velocity (matching.candidates(residual=)).
    cand_residual: bool = False

    def __post_init__(self):
        check_choice("match_mode", self.match_mode, MATCH_MODES)
        check_choice("path_smoothing", self.path_smoothing, PATH_SMOOTHINGS)
        if self.chunk < 1:
            raise DataError(f"chunk must be >= 1, got {self.chunk}")
        if not self.cost_temperature > 0:
            raise DataError(f"cost_temperature must be > 0, got {self.cost_temperature}")


class Prediction(NamedTuple):
    """Output of the per-query stages for a chunk of B queries (agent frame)."""

    traj: jax.Array  # [B, p, 2]
    dest: jax.Array  # [B, 2]
    reached: jax.Array  # [B] bool  the path reached the destination cell
    target_inside: jax.Array  # [B] bool  the destination lies inside the grid
    iterations: jax.Array  # [B] int  Bellman-Ford sweeps to convergence


class Diagnostics(NamedTuple):
    """Counts over one batch of full-model predictions (host-side Python numbers)."""

    n: int  # queries
    unreached: int  # paths that did not reach their destination (straight-line fallback)
    dest_outside_grid: int  # destinations clipped into the grid
    nonfinite_fallback: int  # non-finite trajectories replaced by constant velocity
    mean_scored: float  # database structures whose Res was computed, per query
    max_iterations: int  # most Bellman-Ford sweeps of any query


class LocalForecast(NamedTuple):
    """``PFMap.forecast_local``: trajectories and their diagnostics."""

    traj: np.ndarray  # [B, p, 2] agent frame (constant velocity where non-finite)
    diagnostics: Diagnostics


class LocalMaps(NamedTuple):
    """``PFMap.maps_local``: everything a figure of the model draws (agent frame, NumPy)."""

    traj: np.ndarray  # [B, p, 2]
    pred: Prediction  # [B, ...] per-query outputs
    fmap: FeatureMap  # [B, ...] every query's map
    cand: np.ndarray  # [B, k, p, 2]
    cand_mask: np.ndarray  # [B, k]


def predict_one(params: MapParams, cfg: ModelConfig, q: Query, cand, cand_mask) -> tuple[Prediction, FeatureMap]:
    """One query. q: one query's ``Query`` (fields without B); cand [k, p, 2], cand_mask [k].
    Returns (Prediction fields for one query, FeatureMap). The definition: the predictor runs
    ``predict_batch``, tested to give ``jax.vmap(predict_one)`` bit for bit."""
    mcfg = cfg.map
    qm = query_map(params, mcfg, q, cand, cand_mask)
    fm, dest = qm.fmap, qm.dest
    start = q.obs[-1]
    if cfg.path_smoothing == "shortcut":
        traj, reached, iters = _shortcut_path(params, cfg, fm, start, dest)
    else:
        res = shortest_path_predict(
            fm.weights, fm.passable, start, dest, mcfg.grid, mcfg.horizon, params.cost_scale,
            temperature=cfg.cost_temperature, floor=cfg.cost_floor,
        )
        traj, reached, iters = res.traj, res.reached, res.iterations
    return Prediction(traj, dest, reached, fm.target_inside, iters), fm


def _shortcut_path(params: MapParams, cfg: ModelConfig, fm: FeatureMap, start, dest):
    """The hard shortest path with any-angle shortcutting (same fallback when unreached)."""
    g, p = cfg.map.grid, cfg.map.horizon
    cost, cells, length, reached, iters = solve_path(
        fm.weights, fm.passable, start, dest, g, params.cost_scale,
        temperature=cfg.cost_temperature, floor=cfg.cost_floor,
    )
    traj = shortcut_walk(cells, length, start, dest, cost, g, p)
    return traj, reached, iters


def predict_batch(params: MapParams, cfg: ModelConfig, q: Query, cand, cand_mask) -> tuple[Prediction, FeatureMap]:
    """``predict_one`` over a batch, the same bits as ``jax.vmap(predict_one)`` (tested on
    every test query of the five scenes): q fields [B, ...], cand [B, k, p, 2], cand_mask
    [B, k] -> (Prediction [B, ...], FeatureMap [B, ...]).

    The map and path stages run their batch layouts (``maps.batch``, ``path.batch_walk``,
    ``path.batch_shortcut``); the cost map and the relaxation are ``predict_one``'s own,
    vmapped (the relaxation's batch rule).
    """
    mcfg = cfg.map
    g, p = mcfg.grid, mcfg.horizon
    fm, dest, _ = batch_query_map(params, mcfg, q, cand, cand_mask)
    start = q.obs[:, -1]  # [B, 2]
    cost = jax.vmap(lambda w, ok: cell_cost(w, ok, params.cost_scale, temperature=cfg.cost_temperature,
                                            floor=cfg.cost_floor))(fm.weights, fm.passable)  # [B, H, W]
    ti, tj, _ = g.cell_of(dest)
    dist, iters = jax.vmap(lambda c, t: distance_to_target(c, t, cell=g.cell))(cost, jnp.stack([ti, tj], -1))
    paths = batch_shortcut_paths if cfg.path_smoothing == "shortcut" else batch_paths
    traj, reached = paths(dist, cost, start, dest, g, p)
    return Prediction(traj, dest, reached, fm.target_inside, iters), fm


@functools.partial(jax.jit, static_argnames=("cfg",))
def predict_chunk(params: MapParams, cfg: ModelConfig, q: Query, cand, cand_mask) -> Prediction:
    """Batched ``predict_one`` (``predict_batch``): q fields [B, ...], cand [B, k, p, 2],
    cand_mask [B, k] -> Prediction [B, ...]."""
    pred, _ = predict_batch(params, cfg, q, cand, cand_mask)
    return pred


@functools.partial(jax.jit, static_argnames=("cfg",))
def maps_chunk(params: MapParams, cfg: ModelConfig, q: Query, cand, cand_mask) -> tuple[Prediction, FeatureMap]:
    """Like ``predict_chunk`` but also returns every query's FeatureMap (for plots)."""
    return predict_batch(params, cfg, q, cand, cand_mask)


def speed_matched(cand, obs, m: int = 2, lo: float = 0.25, hi: float = 4.0):
    """Candidates rescaled to the query's speed. cand [B, k, p, 2], obs [B, f, 2] -> [B, k, p, 2].

    Query speed: mean of its last m observed displacements. Candidate speed: its first
    future step (its own origin is its last observed position). The ratio is clipped to
    [lo, hi]; a candidate that stands still keeps its future.
    """
    m = min(m, obs.shape[1] - 1)
    vq = np.linalg.norm(obs[:, -1] - obs[:, -1 - m], axis=-1) / m  # [B]
    vc = np.linalg.norm(cand[:, :, 0], axis=-1)  # [B, k]
    ratio = np.where(vc > 1e-3, np.clip(vq[:, None] / np.maximum(vc, 1e-3), lo, hi), 1.0)
    return cand * ratio[..., None, None]


def cvm_fallback(obs, traj):
    """Never hand a NaN to a user: constant velocity wherever a trajectory is non-finite.

    obs [B, f, 2], traj [B, p, 2] (host) -> (traj [B, p, 2], bad [B] bool)."""
    bad = ~np.isfinite(traj).all(axis=(1, 2))
    if bad.any():
        p = traj.shape[1]
        vel = obs[bad, -1] - obs[bad, -2]
        traj = np.array(traj)
        traj[bad] = obs[bad, -1:] + vel[:, None] * np.arange(1, p + 1)[None, :, None]
    return traj, bad


def params_to_json(params: MapParams, path) -> None:
    Path(path).write_text(json.dumps({k: np.asarray(v).tolist() for k, v in params._asdict().items()}, indent=1))


def params_from_json(path) -> MapParams:
    """Load weights written by ``params_to_json`` / ``pfmap tune``; one-line DataError if bad."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such parameter file")
    try:
        raw = json.loads(path.read_text())
        if "params" in raw:
            raw = raw["params"]
        ref = default_params()
        leaves = {}
        for name, default in ref._asdict().items():
            val = jnp.asarray(raw[name], default.dtype)
            if val.shape != default.shape:
                raise ValueError(f"{name} has shape {val.shape}, expected {default.shape}")
            if not bool(jnp.all(jnp.isfinite(val))):
                raise ValueError(f"{name} is not finite")
            leaves[name] = val
    except (ValueError, KeyError, TypeError) as err:
        raise DataError(f"{path}: bad parameter file ({err})") from None
    return MapParams(**leaves)


class PFMap:
    """The full predictor bound to one crowd database (host-side object, jitted inside).

    ``forecast_local(batch)`` -> agent-frame trajectories [B, p, 2] and their
    ``Diagnostics``; ``predict_local(batch)`` the trajectories alone.
    """

    def __init__(self, db: Database, matcher, params: MapParams | None = None, cfg: ModelConfig = ModelConfig(),
                 workers: int | None = None):
        self.db, self.matcher = db, matcher
        # threads that run the jitted chunks concurrently (None: every CPU; 1: one loop);
        # host-side only, so it is not part of the static (jit) configuration
        self.workers = workers
        self.params = default_params() if params is None else params
        self.cfg = cfg

    def candidates(self, batch: Batch):
        """(cand [B, k, p, 2], cand_mask [B, k], scored [B]) from the matcher."""
        k = self.cfg.map.n_candidates
        cand, mask, _res, scored = match_candidates(
            batch, self.db, self.matcher, k, mode=self.cfg.match_mode, residual=self.cfg.cand_residual
        )
        cand = np.asarray(cand)
        if self.cfg.cand_speed_match:
            cand = speed_matched(cand, batch.obs, self.cfg.map.dcs_steps)
        return cand, np.asarray(mask), np.asarray(scored)

    def _run(self, batch: Batch, chunk_fn):
        """``chunk_fn`` (``predict_chunk`` or ``maps_chunk``) over the batch, from threads."""
        cand, cand_mask, scored = self.candidates(batch)
        args = (query_arrays(batch), np.asarray(cand, np.float32), np.asarray(cand_mask))
        out = map_chunks(lambda a: chunk_fn(self.params, self.cfg, *a), args, self.cfg.chunk, self.workers)
        return out, cand, cand_mask, scored

    def forecast_local(self, batch: Batch) -> LocalForecast:
        """Agent-frame trajectories [B, p, 2] of a batch and their ``Diagnostics``."""
        B, p = batch.size, self.cfg.map.horizon
        if B == 0:
            return LocalForecast(np.zeros((0, p, 2)), Diagnostics(0, 0, 0, 0, 0.0, 0))
        pred, _, _, scored = self._run(batch, predict_chunk)
        pred = Prediction(*(np.asarray(x) for x in pred))
        traj, bad = cvm_fallback(batch.obs, pred.traj)
        diag = Diagnostics(
            n=B,
            unreached=int((~pred.reached).sum()),
            dest_outside_grid=int((~pred.target_inside).sum()),
            nonfinite_fallback=int(bad.sum()),
            mean_scored=float(np.mean(scored)),
            max_iterations=int(pred.iterations.max()),
        )
        return LocalForecast(traj, diag)

    def predict_local(self, batch: Batch) -> np.ndarray:
        """Agent-frame trajectories [B, p, 2] (``forecast_local`` without the diagnostics)."""
        return self.forecast_local(batch).traj

    def maps_local(self, batch: Batch) -> LocalMaps:
        """Trajectories, per-query outputs, maps and candidates of a (small) batch, for figures."""
        (pred, fmaps), cand, cand_mask, _ = self._run(batch, maps_chunk)
        pred = Prediction(*(np.asarray(x) for x in pred))
        traj, _ = cvm_fallback(batch.obs, pred.traj)
        return LocalMaps(traj, pred, fmaps, cand, cand_mask)
