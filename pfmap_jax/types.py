"""Shared types and the shape glossary.

  B  query structures (samples) in a batch      N  database structures
  R  representative structures                  K  neighbours per structure (static)
  L  long-term history length (static)          f  observed steps (8), p predicted (8 or 12)
  k  candidates returned by matching (3)        S, C  obstacle segments, circles per structure
  H x W  grid cells of the feature map (35 x 18: rows along the heading, columns lateral)

Inside a ``Batch`` coordinates are in the agent's own frame (origin at its last observed
position, x along its heading, metres): ``world = local @ rotation.T + origin``. ``Batch``
(``data.windows``), ``Query`` (``query_arrays``) and ``Database`` (``data.database``) live
here, at the bottom of the import order."""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


class Batch(NamedTuple):
    """A batch of query structures, padded to fixed shapes, in agent frames; host-side NumPy, masks
    True where the entry is real."""

    obs: np.ndarray  # [B, f, 2]   central agent's observed track
    fut: np.ndarray  # [B, p, 2]   its true future (zeros when unknown)
    fut_known: np.ndarray  # [B] bool  whether ``fut`` holds the truth
    nbr: np.ndarray  # [B, K, f, 2] neighbours' observed tracks
    nbr_mask: np.ndarray  # [B, K, f] bool  neighbour k seen at observed step t
    hist: np.ndarray  # [B, L, 2]  long-term history ending at the last observed step
    hist_mask: np.ndarray  # [B, L] bool
    hist_nn: np.ndarray  # [B, L]  distance to nearest other agent at each history step (inf if alone)
    seg: np.ndarray  # [B, S, 4]  obstacle segments (x1, y1, x2, y2)
    seg_mask: np.ndarray  # [B, S] bool
    circ: np.ndarray  # [B, C, 3]  obstacle circles (x, y, radius)
    circ_mask: np.ndarray  # [B, C] bool
    origin: np.ndarray  # [B, 2]  world position of the agent-frame origin
    rotation: np.ndarray  # [B, 2, 2]  columns are the agent frame's x and y axes in world coords
    scene: np.ndarray  # [B] str  source file stem
    start_frame: np.ndarray  # [B] int  first observed frame number
    agent_id: np.ndarray  # [B] int/float  agent id in the source file
    obs_steps: np.ndarray  # [B] int  real observed steps (< f only for front-padded short tracks)
    # Scoring only (collisions, TrajNet++ types): never part of a ``Query``, never read by a method.
    nbr_fut: np.ndarray  # [B, K, p, 2]  the same K neighbours' true futures (zeros when unknown)
    nbr_fut_mask: np.ndarray  # [B, K, p] bool  neighbour k seen at future step t (False in prediction mode)

    @property
    def size(self) -> int:
        return int(self.obs.shape[0])

    def take(self, idx) -> "Batch":
        """Rows ``idx`` of every field (host-side)."""
        return Batch(*(np.asarray(a)[idx] for a in self))


class Query(NamedTuple):
    """What the jitted per-query stages read of a ``Batch`` (never a future: not ``fut``,
    not ``nbr_fut``; ``tests/methods/test_leakage.py`` checks both). A pytree of
    JAX arrays; shapes below are for a batch, and lose their leading [B] inside a vmap."""

    obs: jax.Array  # [B, f, 2] float32
    nbr: jax.Array  # [B, K, f, 2] float32
    nbr_mask: jax.Array  # [B, K, f] bool
    hist: jax.Array  # [B, L, 2] float32
    hist_mask: jax.Array  # [B, L] bool
    hist_nn: jax.Array  # [B, L] float32 (inf where alone: ``personality`` masks it)
    seg: jax.Array  # [B, S, 4] float32
    seg_mask: jax.Array  # [B, S] bool
    circ: jax.Array  # [B, C, 3] float32
    circ_mask: jax.Array  # [B, C] bool
    obs_steps: jax.Array  # [B] int32  real observed steps


def query_arrays(batch: Batch, dtype=jnp.float32) -> Query:
    """The ``Query`` of a ``Batch``: host -> device, floats as ``dtype``, masks as bool."""

    def conv(a):
        a = np.asarray(a)
        return jnp.asarray(a, bool if a.dtype == bool else dtype)

    return Query(*(conv(getattr(batch, name)) for name in Query._fields[:-1]),
                 obs_steps=jnp.asarray(batch.obs_steps, jnp.int32))


def one_batch(tree):
    """Every array leaf of ``tree`` with a leading batch axis of 1: one query as a batch of one."""
    return jax.tree.map(lambda x: jnp.asarray(x)[None], tree)


def first(tree):
    """Row 0 of every leaf of ``tree``: the query of a batch of one."""
    return jax.tree.map(lambda x: x[0], tree)


class Database(NamedTuple):
    """The crowd database: fixed-shape structures, agent frames, metres (section 3.1); ``scene``,
    ``start_frame`` and ``agent_id`` are host-side bookkeeping, never passed to ``jax.jit``."""

    descriptor: np.ndarray  # [N, D] float32  similarity descriptor
    obs: np.ndarray  # [N, f, 2]  central agent's observed track
    nbr: np.ndarray  # [N, K, f, 2]  neighbours' observed tracks
    nbr_mask: np.ndarray  # [N, K, f] bool
    fut: np.ndarray  # [N, p, 2]  true future
    scene: np.ndarray  # [N] str  source sequence
    start_frame: np.ndarray  # [N] int  first observed frame
    agent_id: np.ndarray  # [N]  agent id in the source file

    @property
    def size(self) -> int:
        return int(self.descriptor.shape[0])

    def take(self, idx) -> "Database":
        """Rows ``idx`` of every field (host-side)."""
        return Database(*(np.asarray(a)[idx] for a in self))


def to_world(local, origin, rotation):
    """Agent frame -> world: local [..., T, 2], origin [..., 2], rotation [..., 2, 2]; the einsum
    ``...ij,...tj->...ti`` plus origin written as its products in einsum's order (same numbers)."""
    local = np.asarray(local, dtype=np.result_type(local, rotation, origin, np.float32))
    rotation, origin = np.asarray(rotation), np.asarray(origin)
    out = np.empty(np.broadcast_shapes(local.shape, rotation.shape[:-2] + (1, 2)), dtype=local.dtype)
    for i in (0, 1):
        out[..., i] = (0.0 + rotation[..., None, i, 0] * local[..., 0]) + rotation[..., None, i, 1] * local[..., 1]
    out += origin[..., None, :]
    return out


def to_local(world, origin, rotation):
    """World -> agent frame (inverse of ``to_world``)."""
    return np.einsum("...ji,...tj->...ti", rotation, world - origin[..., None, :])
