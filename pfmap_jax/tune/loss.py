"""The differentiable relaxation of the model, its parametrisation, loss and optax step.

Relaxation (``predict_one_soft``)
---------------------------------
The same stages as ``models.pfmap.predict_batch`` for one query -- personality, eq. 14 destination,
the map (``maps.query.query_map``, a batch of one) -- with ``path.soft.soft_path_predict``
(soft Bellman-Ford + expected Boltzmann walk, temperature ``tau``) in place of the hard
shortest path. The destination is smooth in ``dest_w``; the map is linear in ``w0``,
``cand_w``, ``nbr_scale``, ``mu``, ``nu``, ``eta`` and smooth in ``nbr_decay``; the path is
smooth in the map and in ``cost_scale``. The indicator terms (phi_l, phi_v, phi_dmin) have
zero gradient with respect to their thresholds (personality, destination) but a real one
with respect to their values mu, nu, eta. As ``tau -> 0`` the soft prediction tends to the
hard one (tested on real queries).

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

Tuning is a factory (STYLE habit 7): ``make_loss`` returns a pure loss, ``make_step`` a
pure jitted optax step, memoised so that equal settings share one compilation.
"""
from __future__ import annotations

import functools
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import optax

from pfmap_jax.errors import DataError
from pfmap_jax.maps.query import query_map
from pfmap_jax.models.pfmap import ModelConfig
from pfmap_jax.params import MapParams
from pfmap_jax.path.soft import SoftPathResult, soft_path_predict
from pfmap_jax.tune.batches import TuneBatch
from pfmap_jax.types import Query

W0_UNIT = 5.0
POS_FLOOR = 1e-8
SOFT_STEPS = 64  # soft Bellman-Ford sweeps and walk steps (paths of up to 64 cells)
DEFAULT_TAU = 0.05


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
    q: Query,
    cand,
    cand_mask,
    tau,
    *,
    n_iter: int = SOFT_STEPS,
    n_steps: int = SOFT_STEPS,
) -> SoftPathResult:
    """Differentiable ``models.pfmap.predict_batch`` for one query. q: one query's ``Query`` (fields without B),
    cand [k, p, 2], cand_mask [k], tau []. -> SoftPathResult(traj [p, 2], value, arrived)."""
    mcfg = cfg.map
    qm = query_map(params, mcfg, q, cand, cand_mask)
    fm, dest = qm.fmap, qm.dest
    return soft_path_predict(
        fm.weights, fm.passable, q.obs[-1], dest, mcfg.grid, mcfg.horizon, params.cost_scale, tau,
        temperature=cfg.cost_temperature, floor=cfg.cost_floor, n_iter=n_iter, n_steps=n_steps,
    )


def check_supported(cfg: ModelConfig) -> None:
    """The relaxation mirrors the paper's path and raw candidates only."""
    if cfg.path_smoothing != "none" or cfg.cand_speed_match:
        raise DataError("tuning relaxes the plain shortest path on raw candidates: "
                         "use path_smoothing='none' and cand_speed_match=False")



def _smooth_norm(x):
    """``sqrt(|x|^2 + 1e-12)``: the loss's distance, smooth everywhere (not ``grid.safe_norm``)."""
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
        err = _smooth_norm(res.traj - batch.fut)  # [B, p]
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
        raise DataError(f"unknown leaves {sorted(unknown)}; known: {RawParams._fields}")
    keep = RawParams(*(0.0 if name in frozen else 1.0 for name in RawParams._fields))

    @jax.jit
    def step(raw: RawParams, opt_state, batch: TuneBatch):
        value, grads = jax.value_and_grad(loss)(raw, batch)
        grads = jax.tree.map(lambda g, k: g * k, grads, keep)
        updates, opt_state = optimizer.update(grads, opt_state, raw)
        return optax.apply_updates(raw, updates), opt_state, value

    return step
