"""``pfmap_plus``: the map decides where the agent goes, a speed model when.

Over 400 lines: the model, its kinematic baseline and its sampler share the speed model, the
config and the params in one module.

Per query (one agent, agent frame), every piece a named kernel of a lower stage:

1. **Neighbours** from docs/method.md s.2's rectangle (``maps.region``;
   ``MapConfig.neighbour_region``, "centred" here), and the personal distance ``d`` from the
   same rectangle.
2. **Speed model** (``motion.kinematics``): the agent's velocity by ``velocity``
   (``motion.velocity``: the last displacement, a least-squares slope, or that slope over a
   window chosen from the track's jitter), blended with the co-moving neighbours' last
   displacements (the group part of the neighbours term; ``group``); heading its
   direction; ``u_j = |v| r^kappa max(1 - decel j, 0)``; ``s(t)`` the distance after t steps.
   The goal centre is ``D = x_f + s(p) * heading``.
3. **Map** (``maps.feature_map`` with ``scale``): eq. 13's terms on a 35 x 19 grid with the agent at the centre of
   cell (0, 9), its metres per cell scaled per agent so that D and 1 m beyond fit
   (``scale_grid``; ``motion.goal.grid_scale``).
4. **Goal term** (``motion.goal``): the relaxation starts from the goal bowl
   ``w_goal |c - D|^2 / (2 sigma^2)`` (``goal="region"``) or a hard end pinned at D's cell
   (``goal="pinned"``); ``path.relax.relax_from`` then ``path.walk.stopping_descent``, which stops
   where moving no longer beats the terminal cost, so every map term can move the end point.
5. **Timing** (``motion.pace``): the path (exact start, cell centres, D exact when the path
   ends in D's cell; any-angle shortcut, ``smoothing``) walked at ``s(t)``; past its end the
   walk stops (``extend="stop"``) or continues (``"path"``, ``"kinematic"``).

**Scene memory** (optional, ``maps.memory``: the site's world-frame layers and each query's
frame, ``MemoryInput``): D walks ``s(p)`` along the memory's agreeing flow instead of the
straight line (``memory_goal``), and every cell's cost is divided by the memory's lane and
density confidence there (``cell_factor``). Without a memory (``mem=None``) none of it is
traced: the model is the program without the memory terms.

``predict_batch`` is the model for B queries, laid out for the batch (``batch_motion_field``,
``path.shortcut``); one query is a batch of one. It returns the ``Prediction``, the
value function and everything the path stage read (``MotionField``, for figures) and the
path polylines. Fallbacks, all counted in ``Diagnostics``: a start cell that cannot be
entered, or a start with no finite cost-to-go (a pinned D behind a wall), walks the speed
model's straight line; a non-finite trajectory becomes constant velocity
(``common.cvm_fallback``, never seen on validation). In region mode a D behind a wall is not a
failure: the path ends at the best reachable cell (``goal_unreached`` counts them). The
kinematic baseline (method ``kinematic``) is ``kinematic_chunk``: the same speed model
without neighbours or map. ``MotionParams`` holds the continuous parameters; their JSON files
are ``common.params_to_json``'s.
"""
from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pfmap_jax.executables import cached_jit
from pfmap_jax.errors import DataError, check_choice
from pfmap_jax.grid import GridConfig
from pfmap_jax.maps.feature_map import FeatureMap, build_map
from pfmap_jax.maps.memory import MemoryInput, cell_factor, device_layers, memory_goal
from pfmap_jax.maps.personality import personalities
from pfmap_jax.maps.region import region_distance, region_mask
from pfmap_jax.models import common
from pfmap_jax.models.common import Diagnostics, LocalForecast, Prediction, cvm_fallback
from pfmap_jax.motion.goal import GOAL_MODES, grid_scale, pinned_cost, terminal_cost
from pfmap_jax.motion.velocity import check_velocity
from pfmap_jax.motion.velocity import speed_model as velocity_speed_model
from pfmap_jax.motion.pace import EXTEND_RULES, walk_at_profile
from pfmap_jax.params import ALL_TERMS, MapConfig, MapParams, default_params
from pfmap_jax.path.shortcut import batch_shortcut, own_buffer
from pfmap_jax.path.cost import DEFAULT_FLOOR, DEFAULT_TEMPERATURE, cell_cost
from pfmap_jax.path.relax import relax_from
from pfmap_jax.path.walk import stopping_descent
from pfmap_jax.threads import map_chunks
from pfmap_jax.types import Batch, Query, query_arrays

SMOOTHINGS = ("shortcut", "none")
MOTION_GRID = GridConfig(x_min=-0.1, width=3.8)  # 35 x 19 cells; the agent at the centre of cell (0, 9)


class MotionParams(NamedTuple):
    """Every continuous parameter of ``pfmap_plus`` (array leaves; shapes ``[]`` but ``map``)."""

    decel: jax.Array  # []  linear deceleration per step
    kappa: jax.Array  # []  exponent of the straightness speed factor r^kappa
    social_w: jax.Array  # []  weight of the co-moving neighbours' velocities (group term)
    social_sx: jax.Array  # []  metres, spatial spread of the group kernel
    social_sv: jax.Array  # []  relative velocity spread of the group kernel
    w_goal: jax.Array  # []  weight of the goal bowl
    sigma_goal: jax.Array  # []  metres, spread of the goal bowl (only w_goal / sigma^2 matters)
    map: MapParams  # eq. 13's weights


def motion_map_params(dtype=jnp.float32) -> MapParams:
    """The map weights of ``pfmap_plus``: the paper's phi_in (3, 0.1), phi_l 20, phi_v 10; the
    candidates (phi_c) and phi_dmin at 0 (both hurt on validation, results/motion.md)."""
    p = default_params(dtype)
    return p._replace(cand_w=p.cand_w * 0.0, eta=jnp.asarray(0.0, dtype))


def motion_params(decel=0.01, kappa=1.0, social_w=1.0, social_sx=1.5, social_sv=0.3, w_goal=16.0, sigma_goal=1.0,
                  map_params: MapParams | None = None, dtype=jnp.float32) -> MotionParams:
    """A ``MotionParams`` from numbers (defaults: the research's pooled values; the shipped ones
    are the tables of ``methods.plus``)."""
    f = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    return MotionParams(f(decel), f(kappa), f(social_w), f(social_sx), f(social_sv), f(w_goal), f(sigma_goal),
                        motion_map_params(dtype) if map_params is None else map_params)


POSITIVE = ("social_sx", "social_sv", "sigma_goal")  # spreads: > 0; every other scalar >= 0


def params_to_json(params: MotionParams, path) -> None:
    """Write ``params`` as JSON: the scalars by name, the map weights under ``map``."""
    common.params_to_json(params, path)


def _in_range(name: str, value) -> None:
    if name != "map" and not name.startswith("map.") and (float(value) < 0 or (name in POSITIVE and float(value) == 0)):
        raise ValueError(f"{name} = {float(value)} out of range")


def params_from_json(path) -> MotionParams:
    """Load what ``params_to_json`` (or ``experiments/tune_motion.py``) wrote; one-line
    ``DataError`` when the file is missing, malformed, non-finite or out of range."""
    return common.params_from_json(path, motion_params(), _in_range, what="motion parameter file")


def motion_map_config(horizon: int = 12, terms=ALL_TERMS, region: str = "centred") -> MapConfig:
    """The map configuration of ``pfmap_plus``: the centred grid, docs/method.md's neighbour region."""
    return MapConfig(grid=MOTION_GRID, horizon=horizon, terms=frozenset(terms), dcs_rule="recent", dcs_steps=1,
                     neighbour_region=region)


@dataclasses.dataclass(frozen=True)
class MotionConfig:
    """Static configuration (hashable; a jit static argument), checked when made."""

    map: MapConfig = motion_map_config()
    goal: str = "region"  # "region" (goal bowl) or "pinned" (a hard end at D's cell)
    extend: str = "stop"  # past the path's end: "stop", "path" or "kinematic"
    scale_grid: bool = True  # metres per cell scaled per agent so that D fits
    scale_margin: float = 1.0  # metres the scaled grid reaches beyond D
    group: bool = True  # the neighbours term blends co-moving neighbours' velocities
    smoothing: str = "shortcut"  # any-angle shortcut of the cell path, or "none"
    straight_steps: int = 7  # observed steps the straightness r is measured over
    velocity: str = "last"  # the agent's velocity estimator (motion.velocity.VELOCITY_RULES)
    velocity_steps: int = 3  # the "ls" window, observed steps
    velocity_bias: float = 1.0  # the "adaptive" rule's weight of the lag error
    jitter_floor: float = 0.0  # metres: the "adaptive" rule's jitter of a clean track, taken out
    jitter_debias: bool = False  # straightness measured net of the track's jitter
    cost_temperature: float = DEFAULT_TEMPERATURE
    cost_floor: float = DEFAULT_FLOOR
    n_path: int = 64  # longest descended path kept (cells; longer ones are cut and counted)
    sc_window: int = 12  # shortcut: vertices looked ahead (12/8: same scores as 24/12, 2.7x faster)
    sc_samples: int = 8  # shortcut: cost samples per segment
    sc_passes: int = 2
    chunk: int = 512  # queries per jitted call

    def __post_init__(self):
        check_choice("goal", self.goal, GOAL_MODES)
        check_choice("extend", self.extend, EXTEND_RULES)
        check_choice("smoothing", self.smoothing, SMOOTHINGS)
        check_velocity(self.velocity, self.velocity_bias, self.jitter_floor)
        for name in ("straight_steps", "velocity_steps", "n_path", "sc_window", "sc_samples", "sc_passes", "chunk"):
            if getattr(self, name) < 1:
                raise DataError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not self.scale_margin >= 0:
            raise DataError(f"scale_margin must be >= 0, got {self.scale_margin}")
        if not self.cost_temperature > 0:
            raise DataError(f"cost_temperature must be > 0, got {self.cost_temperature}")


# ----------------------------------------------------------------------------- one query


def speed_model(params: MotionParams, cfg: MotionConfig, q: Query, group: bool | None = None):
    """(s [p], heading [2]) of one query; the group blend when ``group`` (default: the
    config's, with the neighbours term on) and q's neighbour mask as given."""
    group = (cfg.group and cfg.map.on("neighbours")) if group is None else group
    return own_speed_model(params, cfg, q.obs, (q.nbr, q.nbr_mask) if group else None)


def own_speed_model(params: MotionParams, cfg: MotionConfig, obs, nbrs=None):
    """(s [p], heading [2]) from obs [f, 2] by ``motion.velocity.speed_model`` under cfg's
    velocity fields; the group blend when ``nbrs`` = (nbr [K, f, 2], nbr_mask [K, f])."""
    return velocity_speed_model(obs, nbrs, (params.social_w, params.social_sx, params.social_sv), params.decel,
                                params.kappa, p=cfg.map.horizon, straight_steps=cfg.straight_steps,
                                rule=cfg.velocity, steps=cfg.velocity_steps, bias=cfg.velocity_bias,
                                floor=cfg.jitter_floor, debias=cfg.jitter_debias)


class MotionField(NamedTuple):
    """What the path stage of one query reads (leading [B] when batched); agent frame."""

    fmap: FeatureMap  # on the scaled grid
    cost: jax.Array  # [H, W] entering cost per metre (+inf impassable)
    step_cost: jax.Array  # [H, W] cost x scale: per cell length of the scaled grid
    terminal: jax.Array  # [H, W] goal bowl (or pinned end), path-cost units
    value: jax.Array  # [H, W] cost-to-go V = min_e path + terminal
    iterations: jax.Array  # [] relaxation sweeps
    s: jax.Array  # [p] distance walked after each step
    heading: jax.Array  # [2]
    dest: jax.Array  # [2] D, metres
    scale: jax.Array  # [] metres-per-cell factor (>= 1)
    start_ij: jax.Array  # [2] int32 start cell on the scaled grid


def _goal_setup(params: MotionParams, cfg: MotionConfig, q: Query, person, mem=None):
    """docs/method.md s.2's region, the speed model, D and the grid scale of one query:
    -> (q with the region's neighbour mask, person with its d, s [p], heading [2], D [2], scale []).
    ``mem``: (layers, MemoryParams, origin [2], rotation [2, 2]): D follows the memory's flow."""
    mcfg, g = cfg.map, cfg.map.grid
    if mcfg.neighbour_region != "all":
        person = person._replace(d=region_distance(q.obs, q.nbr, q.nbr_mask, mcfg.neighbour_region))
        q = q._replace(nbr_mask=region_mask(q.obs, q.nbr, q.nbr_mask, mcfg.neighbour_region))
    s, head = speed_model(params, cfg, q)
    if mem is None:
        dest = q.obs[-1] + s[-1] * head
    else:
        dest = memory_goal(*mem, q.obs[-1], head, s)
    scale = grid_scale(g, dest, s[-1], cfg.scale_margin) if cfg.scale_grid else jnp.asarray(1.0, dest.dtype)
    return q, person, s, head, dest, scale


def _solve(params: MotionParams, cfg: MotionConfig, q: Query, fm: FeatureMap, s, head, dest, scale,
           mem=None) -> MotionField:
    """Costs, goal term and value function of one query's scaled map (``mem`` as
    ``_goal_setup``'s: the cell costs divided by the memory's ``cell_factor``)."""
    mcfg, g = cfg.map, cfg.map.grid
    per_m = cell_cost(fm.weights, fm.passable, params.map.cost_scale, temperature=cfg.cost_temperature,
                      floor=cfg.cost_floor)
    if mem is not None:
        per_m = per_m * cell_factor(*mem, g.centres() * scale, head)
    cost = per_m * scale
    if cfg.goal == "region" and mcfg.on("destination"):
        init = terminal_cost(g, fm.passable, dest, scale, params.w_goal, params.sigma_goal)
    elif cfg.goal == "region":  # the goal term switched off: stopping is free everywhere
        init = jnp.where(fm.passable, 0.0, jnp.inf).astype(cost.dtype)
    else:
        init = pinned_cost(g, fm.target_ij, cost.dtype)
    value, iters = relax_from(cost, init, cell=g.cell)
    si, sj, _ = g.cell_of(q.obs[-1] / scale)
    return MotionField(fm, per_m, cost, init, value, iters, s, head, dest, scale, jnp.stack([si, sj]))


def _per_query(mem: MemoryInput | None):
    """(per-query memory tuple [B, ...] for a vmap, its in_axes): the layers and weights unbatched."""
    if mem is None:
        return None, None
    return (mem.layers, mem.params, mem.origin, mem.rotation), (None, None, 0, 0)


def batch_motion_field(params: MotionParams, cfg: MotionConfig, q: Query, cand, cand_mask,
                       mem: MemoryInput | None = None) -> MotionField:
    """Speed model, scaled map, goal and value function of B queries, the personality and the map
    laid out for the batch (``maps.personality.personalities``, ``maps.feature_map.build_map``).

    Args:
      q: ``Query`` fields [B, ...]; cand [B, k, p, 2] residual candidates (masked off when
        unused); cand_mask [B, k]; mem: the site's memory and the B queries' frames, or None.
    Returns:
      ``MotionField`` with leading axis B.
    """
    person = personalities(q.hist, q.hist_mask, q.hist_nn, f=q.obs.shape[1])
    m, m_axes = _per_query(mem)
    q, person, s, head, dest, scale = jax.vmap(lambda a, pr, mm: _goal_setup(params, cfg, a, pr, mm),
                                               in_axes=(0, 0, m_axes))(q, person, m)
    mconf = cfg.map.replace(neighbour_region="all")  # the region is applied above, once
    fm = build_map(params.map, mconf, q.obs, q.nbr, q.nbr_mask, tuple(person), q.seg, q.seg_mask, q.circ, q.circ_mask,
                   cand, cand_mask, dest, scale=scale)
    # the map's weights and passability as buffers of their own (behind a cond on a predicate
    # XLA cannot fold: every scale is >= 1): XLA otherwise fuses the whole map into each of
    # its consumers (costs, goal term, the shortcut's cost map) and computes it several times
    w, ok = own_buffer((fm.weights, fm.passable), jnp.all(scale > 0))
    fm = fm._replace(weights=w, passable=ok)
    return jax.vmap(lambda a, f, ss, h, d, sc, mm: _solve(params, cfg, a, f, ss, h, d, sc, mm),
                    in_axes=(0, 0, 0, 0, 0, 0, m_axes))(q, fm, s, head, dest, scale, m)


def raw_polyline(cfg: MotionConfig, field: MotionField, cells, length, start_xy):
    """The descended path in metres before any shortcut: exact start, inner cell centres, D
    exact when the path ends in D's cell (else that cell's centre). -> (verts [n_path, 2],
    n [] real vertices, at_d [] bool)."""
    g, scale = cfg.map.grid, field.scale
    k = jnp.arange(cells.shape[0])
    centres = g.centre_of(cells[:, 0], cells[:, 1]).astype(start_xy.dtype) * scale
    at_d = jnp.all(cells[length - 1] == field.fmap.target_ij)
    end = jnp.where(at_d, field.dest, centres[length - 1])
    n = jnp.maximum(length, 2)
    verts = jnp.where((k == 0)[:, None], start_xy, centres)
    verts = jnp.where((k >= n - 1)[:, None], end, verts)
    verts = jnp.where((length == 1) & ~at_d, jnp.broadcast_to(start_xy, verts.shape), verts)
    return verts, n, at_d


def _descended(cfg: MotionConfig, q: Query, field: MotionField):
    """The descent on one query's field and its raw polyline: -> (Descent, verts [n_path, 2],
    n [], at_d [])."""
    des = stopping_descent(field.value, field.step_cost, field.terminal, field.start_ij, cell=cfg.map.grid.cell,
                  n_max=cfg.n_path)
    verts, n, at_d = raw_polyline(cfg, field, des.cells, des.length, q.obs[-1])
    return des, verts, n, at_d


def _finish(cfg: MotionConfig, q: Query, field: MotionField, des, verts, at_d) -> Prediction:
    """The walk of the (shortcut) polyline and the diagnostics of one query."""
    g = cfg.map.grid
    si, sj = field.start_ij[0], field.start_ij[1]
    start = q.obs[-1]
    traj = walk_at_profile(verts, field.s, field.heading, cfg.extend)
    kin = start + field.s[:, None] * field.heading
    ok = jnp.isfinite(field.value[si, sj]) & jnp.isfinite(field.step_cost[si, sj])
    traj = jnp.where(ok & jnp.all(jnp.isfinite(traj)), traj, kin)
    _, _, fits1 = g.cell_of(field.dest)
    _, _, fits = g.cell_of(field.dest / field.scale)
    near = jnp.max(jnp.abs(des.cells[des.length - 1] - field.fmap.target_ij)) <= 1
    return Prediction(traj, field.dest, reached=ok & near & fits, target_inside=fits, iterations=field.iterations,
                      scale=field.scale, started=ok, inside_unscaled=fits1, truncated=des.truncated)


def predict_batch(params: MotionParams, cfg: MotionConfig, q: Query, cand, cand_mask,
                  mem: MemoryInput | None = None):
    """The model for B queries (agent frame): the map (``batch_motion_field``), the descent and
    the shortcut laid out for the batch (``path.shortcut``: it prices only the look-aheads
    of the vertex each row stands on).

    Args:
      q: ``Query`` fields [B, ...]; cand [B, k, p, 2]; cand_mask [B, k]; mem: the site's
        memory (``MemoryInput``, origin/rotation [B, ...]) or None.
    Returns:
      (Prediction [B, ...], MotionField [B, ...], verts [B, n_path, 2] the path polylines).
    """
    field = batch_motion_field(params, cfg, q, cand, cand_mask, mem)
    des, verts, n, at_d = jax.vmap(lambda a, f: _descended(cfg, a, f))(q, field)
    if cfg.smoothing == "shortcut":
        sc = field.scale[:, None, None]
        verts = batch_shortcut(verts / sc, n, field.cost, cfg.map.grid, window=cfg.sc_window,
                               samples=cfg.sc_samples, passes=cfg.sc_passes) * sc
    pred = jax.vmap(lambda a, f, d, v, t: _finish(cfg, a, f, d, v, t))(q, field, des, verts, at_d)
    return pred, field, verts


@cached_jit(static_argnames=("cfg",))
def predict_chunk(params: MotionParams, cfg: MotionConfig, q: Query, cand, cand_mask, mem=None) -> Prediction:
    """``predict_batch``'s Prediction, jitted: q fields [B, ...], cand [B, k, p, 2], cand_mask [B, k]."""
    return predict_batch(params, cfg, q, cand, cand_mask, mem)[0]


@cached_jit(static_argnames=("cfg",))
def fields_chunk(params: MotionParams, cfg: MotionConfig, q: Query, cand, cand_mask, mem=None):
    """``predict_batch`` jitted with every field and path polyline (figures)."""
    return predict_batch(params, cfg, q, cand, cand_mask, mem)


@cached_jit(static_argnames=("cfg",))
def kinematic_chunk(params: MotionParams, cfg: MotionConfig, obs):
    """The kinematic baseline: the speed model without neighbours or map, walked straight.
    obs [B, f, 2] -> [B, p, 2] (only decel, kappa, ``straight_steps`` and the velocity fields are read)."""

    def one(o):
        s, head = own_speed_model(params, cfg, o)
        return o[-1] + s[:, None] * head

    return jax.vmap(one)(obs)


# ----------------------------------------------------------------------------- host side


_NO_DIAGNOSTICS = Diagnostics(n=0, blocked_start=0, goal_unreached=0, scaled=0, dest_outside_unscaled=0,
                              dest_outside_grid=0, truncated=0)


def no_candidates(batch: Batch, p: int):
    """Masked-off candidates (the map's phi_c off): (cand [B, 1, p, 2], mask [B, 1])."""
    return np.zeros((batch.size, 1, p, 2), np.float32), np.zeros((batch.size, 1), bool)


class MotionModel:
    """``pfmap_plus`` bound to its parameters (host-side object, jitted inside).

    ``candidates``: optional ``batch -> (cand [B, k, p, 2], mask [B, k])`` (residual candidates
    for phi_c); None when the candidate weights are 0 (no database, no matching).
    ``workers``: threads running the jitted chunks (None: every CPU; results identical).
    ``memory``: optional (``maps.memory.MemoryLayers`` of the site, ``MemoryParams``): the
    layers go to the device once and every chunk reads them with its queries' frames."""

    def __init__(self, params: MotionParams, cfg: MotionConfig = MotionConfig(), candidates=None,
                 workers: int | None = None, memory=None):
        self.params, self.cfg, self.candidates, self.workers = params, cfg, candidates, workers
        self.memory = None if memory is None else (device_layers(memory[0]), memory[1])

    def _inputs(self, batch: Batch):
        p = self.cfg.map.horizon
        cand, mask = self.candidates(batch) if self.candidates else no_candidates(batch, p)
        base = (query_arrays(batch), np.asarray(cand, np.float32), np.asarray(mask, bool))
        if self.memory is None:
            return base
        return base + (np.asarray(batch.origin, np.float32), np.asarray(batch.rotation, np.float32))

    def _chunk_fn(self, fn):
        """One chunk of ``_inputs`` -> fn(params, cfg, q, cand, mask[, MemoryInput])."""
        if self.memory is None:
            return lambda a: fn(self.params, self.cfg, *a)
        layers, mp = self.memory
        return lambda a: fn(self.params, self.cfg, a[0], a[1], a[2], MemoryInput(layers, mp, a[3], a[4]))

    def forecast_local(self, batch: Batch) -> LocalForecast:
        """Agent-frame trajectories [B, p, 2] and their ``Diagnostics``."""
        B, p = batch.size, self.cfg.map.horizon
        if B == 0:
            return LocalForecast(np.zeros((0, p, 2)), _NO_DIAGNOSTICS)
        # always cfg.chunk rows per call (a smaller batch is padded): XLA compiles other shapes
        # with other fusions, whose float rounding can move a path (up to 0.38 m seen at univ
        # between chunks of 256 and 512), so a query's forecast must not depend on its batch
        pred = map_chunks(self._chunk_fn(predict_chunk), self._inputs(batch), self.cfg.chunk, self.workers)
        traj, bad = cvm_fallback(batch.obs, np.asarray(pred.traj))
        diag = Diagnostics(
            n=B, blocked_start=int((~pred.started).sum()), goal_unreached=int((~pred.reached).sum()),
            scaled=int((pred.scale > 1.0).sum()), dest_outside_unscaled=int((~pred.inside_unscaled).sum()),
            dest_outside_grid=int((~pred.target_inside).sum()), truncated=int(pred.truncated.sum()),
            nonfinite_fallback=int(bad.sum()), max_iterations=int(pred.iterations.max()))
        return LocalForecast(traj, diag)

    def fields_local(self, batch: Batch):
        """(Prediction, MotionField, verts) of a (small) batch, for figures (compiled at the
        batch's own size: its path agrees with ``forecast_local``'s to float rounding, not bit
        for bit)."""
        chunk = min(self.cfg.chunk, batch.size)
        return map_chunks(self._chunk_fn(fields_chunk), self._inputs(batch), chunk, 1)


def kinematic_local(params: MotionParams, cfg: MotionConfig, batch: Batch) -> np.ndarray:
    """The kinematic baseline of a batch: agent-frame [B, p, 2] (host side)."""
    if batch.size == 0:
        return np.zeros((0, cfg.map.horizon, 2))
    return np.asarray(kinematic_chunk(params, cfg, jnp.asarray(batch.obs, jnp.float32)))

