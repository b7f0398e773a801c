"""Shared types and the shape glossary.

Shape glossary (used in every docstring and ``# [..]`` comment of the package):

  B  query structures (samples) in a batch
  N  database structures
  R  representative structures
  K  neighbours kept per structure (static, ``WindowConfig.max_neighbours``)
  L  long-term history length kept per agent (static, ``WindowConfig.history_len``)
  f  observed steps (8), p predicted steps (8 or 12)
  k  candidates returned by matching (3)
  H x W  grid cells of the feature map (35 x 18: rows along the heading, columns lateral)
  S  obstacle segments per structure, C obstacle circles per structure

All coordinates inside a ``Batch`` are in the agent's own frame (origin at its last
observed position, x along its observed heading, metres). ``origin`` and ``rotation``
take them back to the world: ``world = local @ rotation.T + origin``.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Batch(NamedTuple):
    """A batch of query structures, padded to fixed shapes, in agent frames.

    Host-side arrays (NumPy); every field is converted to a JAX array by the jitted
    stages that read it. Masks are ``True`` where the entry is real.
    """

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

    @property
    def size(self) -> int:
        return int(self.obs.shape[0])

    def take(self, idx) -> "Batch":
        """Rows ``idx`` of every field (host-side)."""
        return Batch(*(np.asarray(a)[idx] for a in self))


def to_world(local, origin, rotation):
    """Agent frame -> world. local [..., T, 2], origin [..., 2], rotation [..., 2, 2]."""
    return np.einsum("...ij,...tj->...ti", rotation, local) + origin[..., None, :]


def to_local(world, origin, rotation):
    """World -> agent frame (inverse of ``to_world``)."""
    return np.einsum("...ji,...tj->...ti", rotation, world - origin[..., None, :])
