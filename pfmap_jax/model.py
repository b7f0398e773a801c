"""The full model: matching -> personality -> destination -> feature map -> shortest path.

``PFMap`` binds a crowd database and its matcher (host-side, built once per scene) to the
jitted, vmapped per-query stages. ``predict_local`` returns agent-frame trajectories and
the diagnostics a user needs to trust them (unreached destinations, destinations outside
the grid, matching overflow).

Ablations switch map terms off by name (``MapConfig.terms``). Without the destination
term the path still needs an end: eq. 14 is then taken with the candidate weights set to
zero, i.e. the constant-speed point ``D_cs`` alone (documented, and reported as such).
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

from .destination import predict_destination
from .feature_map import FeatureMap, build_map
from .io import DataError
from .params import MapConfig, MapParams, default_params
from .personality import personality
from .path.cost import DEFAULT_FLOOR, DEFAULT_TEMPERATURE
from .path.smoothing import shortcut_walk
from .path.solve import shortest_path_predict, solve_path
from .threads import map_chunks
from .types import Batch


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """Static configuration of the full model (hashable; a jit static argument)."""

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
    # segments that cost no more on the same map (smoothing.py); "none" is the paper's path.
    path_smoothing: str = "none"
    # Deviation (measured): candidates as the query's constant-velocity future plus each
    # match's deviation from its own constant velocity (methods_sim.candidates(residual=)).
    cand_residual: bool = False


class Prediction(NamedTuple):
    """Output of the per-query stages for a chunk of B queries (agent frame)."""

    traj: jax.Array  # [B, p, 2]
    dest: jax.Array  # [B, 2]
    reached: jax.Array  # [B] bool  the path reached the destination cell
    target_inside: jax.Array  # [B] bool  the destination lies inside the grid
    iterations: jax.Array  # [B] int  Bellman-Ford sweeps to convergence


def _destination(params: MapParams, mcfg: MapConfig, obs, cand, cand_mask, obs_steps):
    if not mcfg.on("destination"):
        cand_mask = jnp.zeros_like(cand_mask)
    return predict_destination(params, mcfg, obs, cand, cand_mask, obs_steps)


def query_map(params: MapParams, mcfg: MapConfig, q, cand, cand_mask):
    """Personality, destination (eq. 14) and feature map (eq. 13) of one query.

    q: one query's arrays (``query_arrays`` without B), cand [k, p, 2], cand_mask [k].
    Returns (dest [2], FeatureMap). Shared by the hard model and the soft relaxation.
    """
    f = q["obs"].shape[0]
    person = personality(q["hist"], q["hist_mask"], q["hist_nn"], f=f)
    dest = _destination(params, mcfg, q["obs"], cand, cand_mask, q["obs_steps"])
    fm = build_map(
        params, mcfg, q["obs"], q["nbr"], q["nbr_mask"], tuple(person), q["seg"], q["seg_mask"],
        q["circ"], q["circ_mask"], cand, cand_mask, dest,
    )
    return dest, fm


def predict_one(params: MapParams, cfg: ModelConfig, q, cand, cand_mask):
    """One query. q: a dict of one query's arrays (Batch fields without B); cand [k, p, 2],
    cand_mask [k]. Returns (Prediction fields for one query, FeatureMap)."""
    mcfg = cfg.map
    dest, fm = query_map(params, mcfg, q, cand, cand_mask)
    start = q["obs"][-1]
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


QUERY_FIELDS = ("obs", "nbr", "nbr_mask", "hist", "hist_mask", "hist_nn", "seg", "seg_mask", "circ", "circ_mask")


def query_arrays(batch: Batch, dtype=jnp.float32) -> dict:
    """The per-query arrays the jitted stages read (never the future). Host -> device."""
    out = {}
    for name in QUERY_FIELDS:
        a = np.asarray(getattr(batch, name))
        out[name] = jnp.asarray(a, bool if a.dtype == bool else dtype)
    # inf (alone) stays inf: personality() masks non-finite distances itself
    out["obs_steps"] = jnp.asarray(batch.obs_steps, jnp.int32)
    return out


@functools.partial(jax.jit, static_argnames=("cfg",))
def predict_chunk(params: MapParams, cfg: ModelConfig, q: dict, cand, cand_mask) -> Prediction:
    """Batched ``predict_one``: q fields [B, ...], cand [B, k, p, 2], cand_mask [B, k]."""
    pred, _ = jax.vmap(lambda qq, c, m: predict_one(params, cfg, qq, c, m))(q, cand, cand_mask)
    return pred


@functools.partial(jax.jit, static_argnames=("cfg",))
def maps_chunk(params: MapParams, cfg: ModelConfig, q: dict, cand, cand_mask) -> tuple[Prediction, FeatureMap]:
    """Like ``predict_chunk`` but also returns every query's FeatureMap (for plots)."""
    return jax.vmap(lambda qq, c, m: predict_one(params, cfg, qq, c, m))(q, cand, cand_mask)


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

    ``predict_local(batch)`` -> agent-frame trajectories [B, p, 2]; the diagnostics of the
    last call are in ``self.last``.
    """

    def __init__(self, db, matcher, params: MapParams | None = None, cfg: ModelConfig = ModelConfig(),
                 workers: int | None = None):
        from .methods_sim import candidates

        self.db, self.matcher = db, matcher
        # threads that run the jitted chunks concurrently (None: every CPU; 1: one loop);
        # host-side only, so it is not part of the static (jit) configuration
        self.workers = workers
        self.params = default_params() if params is None else params
        self.cfg = cfg
        self._candidates = candidates
        self.last: dict = {}

    def candidates(self, batch: Batch):
        """(cand [B, k, p, 2], cand_mask [B, k], scored [B]) from the matcher."""
        k = self.cfg.map.n_candidates
        cand, mask, _res, scored = self._candidates(
            batch, self.db, self.matcher, k, mode=self.cfg.match_mode, residual=self.cfg.cand_residual
        )
        cand = np.asarray(cand)
        if self.cfg.cand_speed_match:
            cand = speed_matched(cand, batch.obs, self.cfg.map.dcs_steps)
        return cand, np.asarray(mask), np.asarray(scored)

    def predict_local(self, batch: Batch, *, return_maps: bool = False):
        B = batch.size
        p = self.cfg.map.horizon
        if B == 0:
            self.last = {"n": 0}
            return np.zeros((0, p, 2))
        cand, cand_mask, scored = self.candidates(batch)
        q = query_arrays(batch)
        chunks = (q, np.asarray(cand, np.float32), np.asarray(cand_mask))
        if return_maps:
            pred, fmaps = map_chunks(lambda a: maps_chunk(self.params, self.cfg, *a), chunks, self.cfg.chunk,
                                     self.workers)
        else:
            pred = map_chunks(lambda a: predict_chunk(self.params, self.cfg, *a), chunks, self.cfg.chunk,
                              self.workers)
        pred = Prediction(*(np.asarray(x) for x in pred))
        traj, bad = cvm_fallback(batch.obs, pred.traj)  # counted below
        self.last = {
            "n": B,
            "unreached": int((~pred.reached).sum()),
            "dest_outside_grid": int((~pred.target_inside).sum()),
            "nonfinite_fallback": int(bad.sum()),
            "mean_scored": float(np.mean(scored)),
            "max_iterations": int(pred.iterations.max()),
        }
        if return_maps:
            return traj, pred, fmaps, cand, cand_mask
        return traj
