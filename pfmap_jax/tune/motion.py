"""Gradient tuning of ``pfmap_plus`` (``models.plus``) through the soft path, with optax.

``soft_predict_one`` keeps the model's speed model (``models.plus.speed_model`` under the
config's velocity fields, so the adaptive least-squares velocity of today's defaults, and the
group blend), docs/method.md's neighbour region, the scaled map and the goal bowl, and
replaces the hard path by ``path.soft``'s ``soft_relax_from``: a soft relaxation with the goal
bowl as a stop action (temperature ``tau``), the expected positions of the Boltzmann walk,
walked at ``s(t)`` by the same ``walk_at_profile``. The grid scale only sizes the grid
(``stop_gradient``). Impassable cells cost ``path.soft.BLOCKED_COST`` per metre and cannot be
stopped in (``UNREACHED``), so everything is finite. As ``tau -> 0`` the Boltzmann walk
becomes the average of the tied cell descents, which lies close to the hard model's
any-angle (shortcut) path: with ``methods.plus.plus_config``'s defaults the soft and hard
``predict_batch`` agree to a few centimetres on average, clean and with tracker noise
(``tests/tune/test_motion_tune.py``). No candidates (phi_c has weight 0 in ``pfmap_plus``).

Tuned leaves (``TUNED``), every continuous parameter with a gradient: the speed model
(``decel``, ``kappa``), the group term (``social_w``, ``social_sx``, ``social_sv``), the
goal weight ``w_goal`` (its spread ``sigma_goal`` is a gauge freedom: only
``w_goal / sigma^2`` enters, so it stays fixed) and the map weights ``w0`` (signed, raw
``w0 / SIGNED_UNIT``), ``nbr_scale``, ``mu``, ``nu``, ``cost_scale``. Positive leaves are
``POS_FLOOR + exp(raw)``, so an adam step moves every leaf by about the same fraction.
``eta`` stays at its value (0 in ``pfmap_plus``: phi_dmin off), ``cand_w`` too. With a
scene memory (``maps.memory``) its three weights (``MEMORY_TUNED``: lane and density terms of
the cell cost, the goal's bend along the flow) are tuned too, as themselves, projected onto
``>= 0`` after every step.

Factories (STYLE habit 7): ``make_motion_step`` returns a pure jitted optax step.
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import optax

from pfmap_jax.maps.memory import MemoryInput, MemoryParams, cell_factor, memory_goal
from pfmap_jax.maps.personality import personality
from pfmap_jax.maps.region import region_distance, region_mask
from pfmap_jax.maps.query import scaled_map
from pfmap_jax.motion.goal import grid_scale
from pfmap_jax.motion.pace import walk_at_profile
from pfmap_jax.models.plus import MotionConfig, MotionParams, speed_model
from pfmap_jax.path.cost import cell_cost
from pfmap_jax.path.soft import BLOCKED_COST, UNREACHED
from pfmap_jax.path.soft import soft_relax_from, soft_rollout
from pfmap_jax.types import Query

TUNED = ("decel", "kappa", "social_w", "social_sx", "social_sv", "w_goal")
MAP_TUNED = ("w0", "nbr_scale", "mu", "nu", "cost_scale")
MEMORY_TUNED = ("path_w", "density_w", "goal_w")  # maps.memory.MemoryParams, when a memory is given
SIGNED = ("w0",)
SIGNED_UNIT = 5.0  # raw = w0 / 5: the paper's 5 is raw 1, so adam moves it ~lr relative like the others
POS_FLOOR = 1e-4
SOFT_TAU = 0.01
N_SOFT = 64  # soft sweeps and walk steps (the 35-row grid's longest useful path)


def _pos_inv(x):
    return jnp.asarray(np.log(np.maximum(np.asarray(x, np.float64) - POS_FLOOR, 1e-12)), jnp.float32)


def _pos(r):
    return POS_FLOOR + jnp.exp(r)


def unconstrain(params: MotionParams, mp: MemoryParams | None = None) -> dict:
    """The tuned leaves of ``params`` as unconstrained reals (``{name: []}``; map ones as
    ``map.<name>``), and of the memory's weights ``mp`` when given (``memory.<name>``)."""
    raw = {k: _pos_inv(getattr(params, k)) for k in TUNED}
    for k in MAP_TUNED:
        v = getattr(params.map, k)
        raw["map." + k] = jnp.asarray(v / SIGNED_UNIT, jnp.float32) if k in SIGNED else _pos_inv(v)
    for k in MEMORY_TUNED if mp is not None else ():
        raw["memory." + k] = jnp.asarray(getattr(mp, k), jnp.float32)
    return raw


def constrain_memory(raw: dict, base: MemoryParams) -> MemoryParams:
    """``base`` with the memory leaves of ``raw`` (the weights themselves: ``make_motion_step``
    projects them onto >= 0 after each update, so a weight of 0, the memory off, is a start
    with a full gradient and a weight the data pushes below 0 stays at 0)."""
    return base._replace(**{k: raw["memory." + k] for k in MEMORY_TUNED})


def constrain(raw: dict, base: MotionParams) -> MotionParams:
    """``base`` with the tuned leaves from ``raw`` (positives > ``POS_FLOOR``)."""
    top = {k: _pos(raw[k]) for k in TUNED}
    mp = {k: (SIGNED_UNIT * raw["map." + k] if k in SIGNED else _pos(raw["map." + k])) for k in MAP_TUNED}
    return base._replace(**top, map=base.map._replace(**mp))


def soft_predict_one(params: MotionParams, cfg: MotionConfig, q: Query, tau=SOFT_TAU, n_soft: int = N_SOFT,
                     mem=None):
    """Differentiable counterpart of ``models.plus.predict_batch`` for one query (region goal): [p, 2].
    ``mem``: None, or the query's (layers, ``MemoryParams``, origin [2], rotation [2, 2]): the goal
    centre follows the memory's flow and the cell costs are divided by its ``cell_factor``, as
    in the hard model."""
    mcfg, g = cfg.map, cfg.map.grid
    person = personality(q.hist, q.hist_mask, q.hist_nn, f=q.obs.shape[0])
    if mcfg.neighbour_region != "all":
        person = person._replace(d=region_distance(q.obs, q.nbr, q.nbr_mask, mcfg.neighbour_region))
        q = q._replace(nbr_mask=region_mask(q.obs, q.nbr, q.nbr_mask, mcfg.neighbour_region))
    s, head = speed_model(params, cfg, q)
    dest = q.obs[-1] + s[-1] * head if mem is None else memory_goal(*mem, q.obs[-1], head, s)
    scale = (jax.lax.stop_gradient(grid_scale(g, dest, s[-1], cfg.scale_margin)) if cfg.scale_grid
             else jnp.asarray(1.0, dest.dtype))
    p = mcfg.horizon
    cand, cmask = jnp.zeros((1, p, 2), dest.dtype), jnp.zeros((1,), bool)
    fm = scaled_map(params.map, mcfg.replace(neighbour_region="all"), q, person, cand, cmask, dest, scale)
    c = g.centres().astype(dest.dtype) * scale
    cost = cell_cost(fm.weights, fm.passable, params.map.cost_scale, temperature=cfg.cost_temperature,
                     floor=cfg.cost_floor, blocked=BLOCKED_COST)
    if mem is not None:
        cost = cost * cell_factor(*mem, c, head)
    cost = cost * scale
    if mcfg.on("destination"):
        bowl = 0.5 * params.w_goal * jnp.sum((c - dest) ** 2, -1) / (params.sigma_goal ** 2)
    else:
        bowl = jnp.zeros(c.shape[:2], dest.dtype)
    init = jnp.where(fm.passable, bowl, UNREACHED)
    value = soft_relax_from(cost, init, tau, cell=g.cell, n_iter=n_soft)
    si, sj, _ = g.cell_of(q.obs[-1] / scale)
    points = c.at[si, sj].set(q.obs[-1])
    m, _ = soft_rollout(value, cost, init, tau, jnp.stack([si, sj]), points, cell=g.cell, n_steps=n_soft)
    verts = jnp.concatenate([q.obs[-1][None], m])
    return walk_at_profile(verts, s, head, cfg.extend)


def _soft_batch(params: MotionParams, cfg: MotionConfig, q: Query, tau, n_soft: int, mem: MemoryInput | None):
    if mem is None:
        return jax.vmap(lambda a: soft_predict_one(params, cfg, a, tau, n_soft))(q)
    return jax.vmap(lambda a, o, r: soft_predict_one(params, cfg, a, tau, n_soft, (mem.layers, mem.params, o, r)))(
        q, mem.origin, mem.rotation)


@functools.partial(jax.jit, static_argnames=("cfg", "n_soft"))
def soft_predict_chunk(params: MotionParams, cfg: MotionConfig, q: Query, tau=SOFT_TAU, n_soft: int = N_SOFT,
                       mem: MemoryInput | None = None):
    """Batched ``soft_predict_one``: q fields [B, ...] -> [B, p, 2]; ``mem`` as
    ``models.plus.predict_batch``'s (origin, rotation [B, ...])."""
    return _soft_batch(params, cfg, q, tau, n_soft, mem)


def _dist(x):
    return jnp.sqrt(jnp.sum(x * x, -1) + 1e-12)


def soft_loss(raw: dict, base: MotionParams, cfg: MotionConfig, q: Query, fut, tau=SOFT_TAU, n_soft: int = N_SOFT,
              mem: MemoryInput | None = None):
    """Mean ADE + FDE of the soft predictions of q against fut [B, p, 2] (agent frame);
    with ``mem`` its weights are ``constrain_memory(raw, mem.params)``."""
    params = constrain(raw, base)
    if mem is not None:
        mem = mem._replace(params=constrain_memory(raw, mem.params))
    e = _dist(_soft_batch(params, cfg, q, tau, n_soft, mem) - fut)
    return jnp.mean(e) + jnp.mean(e[:, -1])


@functools.lru_cache(maxsize=None)
def make_motion_step(cfg: MotionConfig, lr: float, n_soft: int = N_SOFT):
    """(optimizer, step) with ``step(raw, state, base, q, fut, tau, mem=None) -> (raw, state,
    loss, grads finite)``, pure and jitted; adam at ``lr``, gradients clipped to norm 1
    (``mem``: ``soft_loss``'s; ``raw`` then holds the memory leaves, ``unconstrain(p, mp)``,
    projected onto >= 0 after the update)."""
    opt = optax.chain(optax.clip_by_global_norm(1.0), optax.adam(lr))

    @jax.jit
    def step(raw, state, base, q, fut, tau, mem=None):
        loss, grads = jax.value_and_grad(soft_loss)(raw, base, cfg, q, fut, tau, n_soft, mem)
        finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(grads)]))
        grads = jax.tree_util.tree_map(lambda x: jnp.where(finite, x, 0.0), grads)
        upd, state = opt.update(grads, state, raw)
        raw = optax.apply_updates(raw, upd)
        raw = {k: jnp.maximum(v, 0.0) if k.startswith("memory.") else v for k, v in raw.items()}
        return raw, state, loss, finite

    return opt, step
