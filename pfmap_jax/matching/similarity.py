"""Similarity ``Res(Q, A)`` between structures (section 3.1; docs/method.md for the reading).

A weighted Euclidean distance between fixed-length descriptors, so that a batch of queries
against the database is one matrix product. In the agent frame, with s = unit / sqrt(f - 1)::

    desc = [ s sqrt(w_c) (obs[t] - obs[f-1])                  for t = 0 .. f-2   # 2 (f-1)
           , s sqrt(w_n) Imp_j (x_j, y_j, tau vx_j, tau vy_j)  for j = 1 .. J ]   # 4 J

the history relative to the last position, then the J most influential neighbours at the
last step sorted by ``Imp`` (eqs. 1-2; a missing one is a zero block, the limit of a far one),
tau = 1 s. With ``unit = 10`` Res is the RMS position difference per history point in
decimetres (the paper's delta = 2 is 0.2 m RMS; results/matching.md). Res is a metric, which
makes the representative trees sound; it does not change when a scene is rotated."""
from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp

from pfmap_jax.executables import cached_jit
from pfmap_jax.errors import DataError
from pfmap_jax.maps import influence


@dataclasses.dataclass(frozen=True)
class DescriptorConfig:
    """Static descriptor configuration (fixes D = 2 (f-1) + 4 n_neighbours)."""

    n_neighbours: int = 4  # J: most influential neighbours kept
    central_weight: float = 1.0  # w_c
    neighbour_weight: float = 1.0  # w_n
    velocity_time: float = 1.0  # tau, seconds: m/s -> metres
    dt: float = 0.4  # seconds per step
    unit: float = 10.0  # Res units per metre of RMS (10: decimetres)

    def __post_init__(self):
        if self.n_neighbours < 0:
            raise DataError(f"n_neighbours must be >= 0, got {self.n_neighbours}")
        for name in ("central_weight", "neighbour_weight", "velocity_time"):
            if getattr(self, name) < 0:
                raise DataError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("dt", "unit"):
            if getattr(self, name) <= 0:
                raise DataError(f"{name} must be > 0, got {getattr(self, name)}")


def descriptor_dim(obs_len: int, cfg: DescriptorConfig = DescriptorConfig()) -> int:
    return 2 * (obs_len - 1) + 4 * cfg.n_neighbours


def _descriptor_one(obs, nbr, nbr_mask, cfg: DescriptorConfig):
    """One structure: obs [f, 2], nbr [K, f, 2], nbr_mask [K, f] -> [D]."""
    f = obs.shape[0]
    J = cfg.n_neighbours
    scale = cfg.unit / jnp.sqrt(f - 1.0)  # RMS over the f-1 history points, in Res units
    central = (obs[:-1] - obs[-1]).reshape(-1) * (jnp.sqrt(cfg.central_weight) * scale)  # [2 (f-1)]
    K = nbr.shape[0]
    if K == 0 or J == 0:
        return jnp.concatenate([central, jnp.zeros(4 * J, obs.dtype)])
    imp = influence.neighbour_influence(obs, nbr, nbr_mask, dt=cfg.dt, step=-1)  # [K]
    seen = nbr_mask[:, -1]
    rel = nbr[:, -1] - obs[-1]  # [K, 2]
    has_vel = seen & nbr_mask[:, -2] if f >= 2 else seen
    vel = jnp.where(has_vel[:, None], (nbr[:, -1] - nbr[:, -2]) / cfg.dt, 0.0)  # [K, 2] m/s
    feat = jnp.concatenate([rel, cfg.velocity_time * vel], axis=-1) * imp[:, None]  # [K, 4]
    feat = jnp.where(seen[:, None], feat, 0.0)
    score = jnp.where(seen, imp, -1.0)
    if K < J:  # pad so that top_k always has J entries
        feat = jnp.concatenate([feat, jnp.zeros((J - K, 4), feat.dtype)])
        score = jnp.concatenate([score, jnp.full(J - K, -1.0, score.dtype)])
    _, order = jax.lax.top_k(score, J)  # descending importance
    nb = feat[order].reshape(-1) * (jnp.sqrt(cfg.neighbour_weight) * scale)  # [4 J]
    return jnp.concatenate([central, nb])


@cached_jit(static_argnames="cfg")
def descriptors(obs, nbr, nbr_mask, *, cfg: DescriptorConfig = DescriptorConfig()):
    """Descriptors of a batch. obs [B, f, 2], nbr [B, K, f, 2], nbr_mask [B, K, f] -> [B, D]."""
    obs = jnp.asarray(obs, jnp.float32)
    nbr = jnp.asarray(nbr, jnp.float32)
    return jax.vmap(functools.partial(_descriptor_one, cfg=cfg))(obs, nbr, jnp.asarray(nbr_mask, bool))


def batch_descriptors(batch, cfg: DescriptorConfig = DescriptorConfig()):
    """Descriptors [B, D] of a ``Batch`` (host arrays in, JAX array out)."""
    return descriptors(batch.obs, batch.nbr, batch.nbr_mask, cfg=cfg)


@jax.jit
def sq_dist(q, a):
    """Squared Res of all pairs, ``|q|^2 + |a|^2 - 2 q.a`` clipped at 0: q [B, D], a [N, D] -> [B, N]."""
    qq = jnp.sum(q * q, axis=-1)
    aa = jnp.sum(a * a, axis=-1)
    return jnp.maximum(qq[:, None] + aa[None, :] - 2.0 * (q @ a.T), 0.0)


@cached_jit
def res_matrix(q, a):
    """Res for all pairs (metres): q [B, D], a [N, D] -> [B, N]."""
    return jnp.sqrt(sq_dist(q, a))


@jax.jit
def res_direct(q, a):
    """Res by explicit differences, broadcasting over leading axes: [..., D] -> [...]."""
    d = q - a
    return jnp.sqrt(jnp.sum(d * d, axis=-1))
