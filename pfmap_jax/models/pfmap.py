"""The paper's model: matching -> personality -> destination -> feature map -> shortest path.

``predict_batch`` is the model for B queries (agent frame): the map and path stages laid out
for the batch (``maps.query``, ``path.walk``, ``path.shortcut``); one query is a
batch of one. ``PFMap`` binds a crowd database and its matcher (host-side, built once per
scene) to the jitted chunks (``predict_chunk``). ``forecast_local`` returns agent-frame
trajectories with the ``Diagnostics`` a user needs to trust them (unreached destinations,
destinations outside the grid, non-finite fallbacks, structures scored).

Ablations switch map terms off by name (``MapConfig.terms``); see ``maps.query``.

Sampling: ``sample_local(batch, k, keys, sampler)`` returns the deterministic trajectories,
their diagnostics and k futures per agent (``sample_chunk``, jitted). Sample j applies the
noisy constant-velocity rule of ``methods.noisy_cv`` to the map's goal: the model's mean step
``v = (dest - start) / p`` is turned by heading offsets ``sigma_heading * h_t`` and scaled by
``exp(sigma_speed * s_t)`` (``h, s`` standard normals held over the horizon, or random walks
when ``walk``); the sum of the p steps is the sample's destination and their lengths its pace.
The sample then walks from that destination back to the agent along the Boltzmann policy of
the cost-to-go *to the agent* on the same map at temperature ``tau`` (``path.sample``): one
extra relaxation per agent serves all k destinations. The reversed cell path (shortcut when
``path_smoothing`` says so) is walked at the sample's pace: at step t it has covered the
fraction sum_{i<=t} |step_i| / sum_i |step_i| of its length. A sampled destination whose cell
cannot be entered or reached gives the straight line to it. With a flat map, a straight path
and ``dest`` the constant-velocity point, the ``constant`` samples are the noisy
constant-velocity ones. ``SamplerConfig`` holds the numbers (array leaves: no recompilation).
"""
from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pfmap_jax.executables import cached_jit
from pfmap_jax.errors import DataError, check_choice
from pfmap_jax.maps.query import batch_query_map
from pfmap_jax.maps.feature_map import FeatureMap
from pfmap_jax.matching.candidates import candidates as match_candidates
from pfmap_jax.matching.index import MATCH_MODES
from pfmap_jax.models import common
from pfmap_jax.models.common import Diagnostics, LocalForecast, Prediction, cvm_fallback
from pfmap_jax.params import MapConfig, MapParams, default_params
from pfmap_jax.path.cost import DEFAULT_FLOOR, DEFAULT_TEMPERATURE, cell_cost
from pfmap_jax.path.relax import distance_to_target
from pfmap_jax.path.sample import boltzmann_walk, reversed_cells
from pfmap_jax.path.shortcut import batch_shortcut, batch_shortcut_paths
from pfmap_jax.path.walk import batch_paths, cell_vertices, padded_index, resample_at
from pfmap_jax.threads import map_chunks
from pfmap_jax.types import Batch, Database, Query, query_arrays

PATH_SMOOTHINGS = ("none", "shortcut")


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """Static configuration of the full model (hashable; a jit static argument).

    Every option is checked when the configuration is made (one-line ``DataError``).
    """

    map: MapConfig = MapConfig()
    match_mode: str = "fast"  # matching.MATCH_MODES: "fast" (representatives + range search), "exact", ...
    chunk: int = 1024  # queries per jitted call (the last chunk is padded)
    cost_temperature: float = DEFAULT_TEMPERATURE
    cost_floor: float = DEFAULT_FLOOR
    # Deviation (measured in results/): rescale each candidate future by the query's
    # recent speed over the candidate's first-step speed, so that a well-shaped match at
    # another walking speed still points at a reachable destination. Off in the paper.
    cand_speed_match: bool = False
    # Deviation (measured): "shortcut" replaces runs of the 8-connected path by straight
    # segments that cost no more on the same map (path/shortcut.py); "none" is the paper's path.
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


class LocalMaps(NamedTuple):
    """``PFMap.maps_local``: everything a figure of the model draws (agent frame, NumPy)."""

    traj: np.ndarray  # [B, p, 2]
    pred: Prediction  # [B, ...] per-query outputs
    fmap: FeatureMap  # [B, ...] every query's map
    cand: np.ndarray  # [B, k, p, 2]
    cand_mask: np.ndarray  # [B, k]


def predict_batch(params: MapParams, cfg: ModelConfig, q: Query, cand, cand_mask) -> tuple[Prediction, FeatureMap]:
    """The model for B queries (agent frame).

    Args:
      q: ``Query`` fields [B, ...]; cand [B, k, p, 2] matched futures; cand_mask [B, k].
    Returns:
      (Prediction, FeatureMap), each with leading axis B: traj [B, p, 2], dest [B, 2],
      reached [B], target_inside [B], iterations [B]; the map of every query.
    """
    g, p = cfg.map.grid, cfg.map.horizon
    fm, dest, _ = batch_query_map(params, cfg.map, q, cand, cand_mask)
    start = q.obs[:, -1]  # [B, 2]
    cost = jax.vmap(lambda w, ok: cell_cost(w, ok, params.cost_scale, temperature=cfg.cost_temperature,
                                            floor=cfg.cost_floor))(fm.weights, fm.passable)  # [B, H, W]
    dist, iters = jax.vmap(lambda c, t: distance_to_target(c, t, cell=g.cell))(cost, fm.target_ij)  # cell_of(dest)
    paths = batch_shortcut_paths if cfg.path_smoothing == "shortcut" else batch_paths
    traj, reached = paths(dist, cost, start, dest, g, p)
    return Prediction(traj, dest, reached, fm.target_inside, iters), fm


@cached_jit(static_argnames=("cfg",))
def predict_chunk(params: MapParams, cfg: ModelConfig, q: Query, cand, cand_mask) -> Prediction:
    """``predict_batch``'s Prediction, jitted: q fields [B, ...], cand [B, k, p, 2], cand_mask [B, k]."""
    pred, _ = predict_batch(params, cfg, q, cand, cand_mask)
    return pred


@cached_jit(static_argnames=("cfg",))
def maps_chunk(params: MapParams, cfg: ModelConfig, q: Query, cand, cand_mask) -> tuple[Prediction, FeatureMap]:
    """Like ``predict_chunk`` but also returns every query's FeatureMap (for plots)."""
    return predict_batch(params, cfg, q, cand, cand_mask)


# Shortcutting of sampled paths (path_smoothing = "shortcut"): paths of at most n_max
# vertices, one pass looking ``window`` vertices ahead, ``samples`` cost points per
# segment. The prediction's setting (96, 2 passes, 24, 12) made pfmap_plus's 20 samples
# take 22x its deterministic run on hotel (measured); a longer path keeps its cells.
SAMPLE_SHORTCUT = {"n_max": 48, "window": 16, "samples": 8, "passes": 1}


class SamplerConfig(NamedTuple):
    """The map sampler's numbers (array leaves; see the module docstring)."""

    tau: jax.Array  # [] Boltzmann temperature of the walk, cost units
    sigma_heading: jax.Array  # [] radians: heading noise of the steps
    sigma_speed: jax.Array  # [] log-speed noise of the steps
    walk: jax.Array  # [] bool: the noise is a random walk over the steps (else held constant)


def sample_one(params: MapParams, cfg: ModelConfig, k: int, q: Query, pred: Prediction, cost, key,
               sampler: SamplerConfig):
    """One query's k walks before any shortcut. pred: its ``Prediction`` fields, cost [H, W] its
    cell cost; key: one typed PRNG key. Returns (samples [k, p, 2], reached [k] bool, pace
    [k, p], verts [k, V, 2] the shortcut's input polylines (V = ``SAMPLE_SHORTCUT["n_max"]``),
    n [k] their vertices, fits [k] bool: the walk has at most V vertices)."""
    g, p = cfg.map.grid, cfg.map.horizon
    start = q.obs[-1]
    si, sj, _ = g.cell_of(start)
    start_ij = jnp.stack([si, sj])
    to_start, _ = distance_to_target(cost, start_ij, cell=g.cell)
    n_steps = 2 * (g.rows + g.cols)

    v = (pred.dest - start) / p  # the model's mean step

    def one(key):
        k_dest, k_walk = jax.random.split(key)
        e = jax.random.normal(k_dest, (2, p), start.dtype)
        e = jnp.where(sampler.walk, jnp.cumsum(e, axis=1), e[:, :1])  # [2, p]
        th, scale = sampler.sigma_heading * e[0], jnp.exp(sampler.sigma_speed * e[1])  # [p]
        c, s = jnp.cos(th), jnp.sin(th)
        steps = scale[:, None] * jnp.stack([c * v[0] - s * v[1], s * v[0] + c * v[1]], axis=-1)  # [p, 2]
        dest = start + jnp.sum(steps, axis=0)
        pace = jnp.cumsum(scale) / jnp.sum(scale)  # [p], the last exactly 1
        ti, tj, _ = g.cell_of(dest)
        cells, length, reached = boltzmann_walk(to_start, cost, jnp.stack([ti, tj]), start_ij, k_walk,
                                                sampler.tau, cell=g.cell, n_steps=n_steps)
        length = jnp.where(reached, length, 1)  # not arrived: the straight line, as unreached paths
        path = jnp.where(reached, reversed_cells(cells, length), jnp.broadcast_to(start_ij, cells.shape))
        pace = pace.at[-1].set(1.0)
        pos, ends = padded_index(path[:, 0], path[:, 1], g.cols)[None], (length[None], start[None], dest[None])
        traj = resample_at(cell_vertices(pos, *ends, g, n_steps + 1)[0], pace)
        short = cell_vertices(pos, *ends, g, SAMPLE_SHORTCUT["n_max"])[0]
        n = jnp.maximum(length, 2)
        return traj, reached, pace, short, n, n <= SAMPLE_SHORTCUT["n_max"]

    return jax.vmap(one)(jax.random.split(key, k))


@cached_jit(static_argnames=("cfg", "k"))
def sample_chunk(params: MapParams, cfg: ModelConfig, k: int, q: Query, cand, cand_mask, key_data,
                 sampler: SamplerConfig):
    """k samples of each query: q fields [B, ...], cand [B, k', p, 2], cand_mask [B, k'], key_data
    [B, 2] uint32 (``jax.random.key_data`` of the row keys). -> (samples [B, k, p, 2], reached [B, k]).
    The shortcut (``path_smoothing = "shortcut"``) runs on the B * k walks as one batch."""
    g, p = cfg.map.grid, cfg.map.horizon
    pred, fm = predict_batch(params, cfg, q, cand, cand_mask)
    cost = jax.vmap(lambda w, ok: cell_cost(w, ok, params.cost_scale, temperature=cfg.cost_temperature,
                                            floor=cfg.cost_floor))(fm.weights, fm.passable)  # [B, H, W]
    keys = jax.random.wrap_key_data(key_data)
    traj, reached, pace, short, n, fits = jax.vmap(functools.partial(sample_one, params, cfg, k),
                                                   in_axes=(0, 0, 0, 0, None))(q, pred, cost, keys, sampler)
    if cfg.path_smoothing == "shortcut":  # a lighter shortcut than the prediction's: k per agent
        B = traj.shape[0]
        flat = lambda x: x.reshape((B * k,) + x.shape[2:])  # noqa: E731
        opts = {a: b for a, b in SAMPLE_SHORTCUT.items() if a != "n_max"}
        smooth = batch_shortcut(flat(short), jnp.where(flat(fits), flat(n), 2), cost, g,
                                grid_of=jnp.repeat(jnp.arange(B, dtype=jnp.int32), k), **opts)
        smooth = jax.vmap(resample_at)(smooth, flat(pace)).reshape(B, k, p, 2)
        traj = jnp.where(fits[..., None, None], smooth, traj)
    return traj, reached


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


def params_to_json(params: MapParams, path) -> None:
    """Write the map weights as JSON (``common.params_to_json``)."""
    common.params_to_json(params, path)


def params_from_json(path) -> MapParams:
    """Load weights written by ``params_to_json`` / ``pfmap tune``; one-line DataError if bad."""
    return common.params_from_json(path, default_params())


_NO_DIAGNOSTICS = Diagnostics(n=0, unreached=0, dest_outside_grid=0, mean_scored=0.0)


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
        if db.fut.shape[1] != cfg.map.horizon:  # the candidates are the database's futures
            raise DataError(f"the database's futures have {db.fut.shape[1]} steps but the model predicts "
                            f"{cfg.map.horizon} (build both from one WindowConfig)")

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

    def _run(self, batch: Batch, chunk_fn, *extra, chunk: int | None = None):
        """``chunk_fn`` (``predict_chunk`` or ``maps_chunk``) over the batch, from threads;
        ``extra`` per-row arrays [B, ...] are passed after the candidates; ``chunk`` rows per
        call (default ``cfg.chunk``)."""
        cand, cand_mask, scored = self.candidates(batch)
        args = (query_arrays(batch), np.asarray(cand, np.float32), np.asarray(cand_mask), *extra)
        out = map_chunks(lambda a: chunk_fn(self.params, self.cfg, *a), args, chunk or self.cfg.chunk, self.workers)
        return out, cand, cand_mask, scored

    def forecast_local(self, batch: Batch) -> LocalForecast:
        """Agent-frame trajectories [B, p, 2] of a batch and their ``Diagnostics``."""
        B, p = batch.size, self.cfg.map.horizon
        if B == 0:
            return LocalForecast(np.zeros((0, p, 2)), _NO_DIAGNOSTICS)
        pred, _, _, scored = self._run(batch, predict_chunk)
        return LocalForecast(*self._finish(batch, jax.tree.map(np.asarray, pred), scored))

    def sample_local(self, batch: Batch, k: int, keys, sampler: SamplerConfig):
        """(agent-frame trajectories [B, p, 2], Diagnostics, samples [B, k, p, 2], reached
        [B, k] bool); keys [B] typed PRNG keys (``methods.base.row_keys``). The trajectories
        are ``forecast_local``'s, bit for bit (the sampling calls run on smaller chunks, whose
        float rounding may differ in the last digit); samples that are not finite become
        the agent's constant velocity (never a NaN)."""
        B, p = batch.size, self.cfg.map.horizon
        if B == 0:
            return np.zeros((0, p, 2)), _NO_DIAGNOSTICS, np.zeros((0, k, p, 2)), np.zeros((0, k), bool)
        traj, diag = self.forecast_local(batch)
        samples, reached = self.draw_local(batch, k, keys, sampler)
        return traj, diag, samples, reached

    def draw_local(self, batch: Batch, k: int, keys, sampler: SamplerConfig):
        """The samples alone: (samples [B, k, p, 2] agent frame, reached [B, k] bool), B >= 1."""
        B, p = batch.size, self.cfg.map.horizon
        key_data = np.asarray(jax.random.key_data(keys))

        def chunk_fn(params, cfg, q, cand, cand_mask, kd):
            return sample_chunk(params, cfg, int(k), q, cand, cand_mask, kd, sampler)

        # k walks per row: cfg.chunk // k rows per call keep a call's memory near a deterministic one's
        (samples, reached), _, _, _ = self._run(batch, chunk_fn, key_data, chunk=max(8, self.cfg.chunk // int(k)))
        flat, _ = cvm_fallback(np.repeat(batch.obs, k, axis=0), np.asarray(samples).reshape(B * k, p, 2))
        return flat.reshape(B, k, p, 2), np.asarray(reached)

    def _finish(self, batch: Batch, pred: Prediction, scored):
        """Trajectories with the constant-velocity fallback, and the batch's Diagnostics."""
        B = batch.size
        traj, bad = cvm_fallback(batch.obs, pred.traj)
        diag = Diagnostics(
            n=B,
            unreached=int((~pred.reached).sum()),
            dest_outside_grid=int((~pred.target_inside).sum()),
            nonfinite_fallback=int(bad.sum()),
            mean_scored=float(np.mean(scored)),
            max_iterations=int(pred.iterations.max()),
        )
        return traj, diag

    def predict_local(self, batch: Batch) -> np.ndarray:
        """Agent-frame trajectories [B, p, 2] (``forecast_local`` without the diagnostics)."""
        return self.forecast_local(batch).traj

    def maps_local(self, batch: Batch) -> LocalMaps:
        """Trajectories, per-query outputs, maps and candidates of a (small) batch, for figures."""
        (pred, fmaps), cand, cand_mask, _ = self._run(batch, maps_chunk)
        pred = jax.tree.map(np.asarray, pred)
        traj, _ = cvm_fallback(batch.obs, pred.traj)
        return LocalMaps(traj, pred, fmaps, cand, cand_mask)
