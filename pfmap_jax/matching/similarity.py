"""Similarity ``Res(Q, A)`` between structures (section 3.1, after Lerner et al. 2007).

**Reading** (docs/method.md section 3): a weighted Euclidean distance between fixed-length
descriptors, so that a batch of queries against the database is one matrix product.

Descriptor of a structure (everything in its own agent frame; s = unit / sqrt(f - 1))::

    desc = [ s sqrt(w_c) (obs[t] - obs[f-1])                  for t = 0 .. f-2   # 2 (f-1)
           , s sqrt(w_n) Imp_j (x_j, y_j, tau vx_j, tau vy_j)  for j = 1 .. J ]   # 4 J

* the central agent's observed history relative to its last position (the last point
  is the origin and carries nothing, so it is dropped);
* the ``J`` (default 4) most influential neighbours at the last observed step, sorted by
  ``Imp`` (descending), so that the order in which the window lists neighbours does not
  matter. ``(x_j, y_j)`` is the neighbour's position relative to the central agent,
  ``(vx_j, vy_j)`` its velocity (m/s, last observed displacement / dt; zero if it was
  not seen at the step before), ``tau`` = 1 s turns it into metres. ``Imp_j`` is eqs.
  1-2 (``influence.neighbour_influence`` at the last observed step, central speed in
  m/s). A missing neighbour is a zero block, which is also the limit of a far one
  (Imp -> 0), so the descriptor is continuous in a neighbour walking away.

Then::

    Res(Q, A) = || desc(Q) - desc(A) ||_2
              = unit * sqrt( ( w_c sum_t |q_t - a_t|^2
                             + w_n sum_j |Imp q_j - Imp a_j|^2 ) / (f - 1) )

with ``w_c = w_n = 1`` and ``unit = 10``: Res is the root-mean-square position
difference per history point (the neighbour terms added into the same mean), in
**decimetres**. So the paper's ``delta = 2`` is a window of 0.2 m RMS: two straight
walkers whose speeds differ by dv m/s are ``0.4 dv sqrt(140 / 7)`` = 1.79 dv m RMS =
17.9 dv Res apart, so delta = 2 is about 0.11 m/s of speed, or a 0.2 m lateral offset
held over the history. Measured (``results/matching.md``): the best match of a test query
is typically 2-6 Res away, and with delta = 2 and 28 representatives about a tenth to a
fifth of the database is scored -- the paper's "about 10%". (In plain metres of the
norm, delta = 2 scored two thirds of the database: not a meaningful window.)

Because Res is a Euclidean norm it is a metric, which is what makes the representative
trees sound: ``|Res(A, rep) - Res(Q, rep)| <= Res(Q, A)``, so every structure within
``delta`` of the query lies in the searched window of its tree.

Invariance: descriptors are computed in the agent frame, so Res does not change when a
whole scene is rotated or translated (except for agents that never moved, whose heading
falls back to the world axes -- see ``windows``).
"""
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
    """Squared Res for all pairs, as a matrix product: q [B, D], a [N, D] -> [B, N].

    ``|q|^2 + |a|^2 - 2 q.a``, clipped at 0 (float32 cancellation can go slightly below).
    """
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
