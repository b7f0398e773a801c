"""The neighbours of a structure: the region of METHOD.md s.2 (the ``2w x w`` rectangle).

The windowing keeps the K agents nearest at the last observed step, anywhere in the scene
(``data.windows``). METHOD.md s.2 names a region instead: the neighbours *inside the
2w x w = 7 m x 3.5 m rectangle* of the structure. ``MapConfig.neighbour_region`` picks it:

``all``      (default of ``pfmap``; Table 2) every one of the K nearest
``centred``  the rectangle centred on the agent: ``|x| <= w`` along its heading, ``|y| <= w/2``

A neighbour belongs to the region when its last seen observed position, relative to the
agent's current position and in the agent frame (x along the heading), lies in the
rectangle (borders included); it then keeps its whole observed track (as a database
structure keeps its neighbours' histories).

The personal distance ``d`` (N-factor) from the same region (``region_distance``): the mean
over the f observed steps of the distance from the agent to its nearest neighbour inside
the rectangle around the agent at that step (same axes); steps with nobody inside do not
count, and an agent with nobody inside at any step gets ``d = 0``, which switches phi_dmin
off for it (the map marks cells only when ``d > 0``), as an agent always alone gets in
``personality``. The history-wide ``d`` of ``personality`` would need a region test at
every history step, which the windowing does not store: the observed window is what the
structure holds.

Written for one agent; vmap for a batch.
"""
from __future__ import annotations

import jax.numpy as jnp

from pfmap_jax.errors import check_choice
from pfmap_jax.params import NEIGHBOUR_REGIONS
REGION_LENGTH = 7.0  # 2w metres along the heading
REGION_WIDTH = 3.5  # w metres across it


def in_region(rel, region: str, *, length: float = REGION_LENGTH, width: float = REGION_WIDTH):
    """Whether offsets rel [..., 2] (agent frame, from the agent) lie in ``region`` -> [...] bool."""
    check_choice("neighbour_region", region, NEIGHBOUR_REGIONS)
    x, y = rel[..., 0], rel[..., 1]
    across = jnp.abs(y) <= 0.5 * width
    if region == "all":
        return jnp.ones(x.shape, bool)
    return across & (jnp.abs(x) <= 0.5 * length)  # centred


def last_seen(nbr, nbr_mask):
    """Last seen position [K, 2] of every neighbour and whether it was seen at all [K].
    nbr [K, f, 2], nbr_mask [K, f]."""
    f = nbr.shape[1]
    last = f - 1 - jnp.argmax(nbr_mask[:, ::-1], axis=1)  # [K]
    pos = jnp.take_along_axis(nbr, last[:, None, None], axis=1)[:, 0]
    return pos, jnp.any(nbr_mask, axis=1)


def region_mask(obs, nbr, nbr_mask, region: str):
    """The neighbour mask restricted to ``region``. obs [f, 2], nbr [K, f, 2], nbr_mask [K, f]
    -> [K, f] bool (a neighbour outside the region loses every step)."""
    if region == "all":
        return nbr_mask
    pos, seen = last_seen(nbr, nbr_mask)
    keep = seen & in_region(pos - obs[-1], region)  # [K]
    return nbr_mask & keep[:, None]


def region_distance(obs, nbr, nbr_mask, region: str):
    """Personal distance d [] from ``region`` (module docstring). obs [f, 2], nbr [K, f, 2],
    nbr_mask [K, f]. ``region="all"``: the same mean over every seen neighbour."""
    rel = nbr - obs[None]  # [K, f, 2]
    inside = nbr_mask & in_region(rel, region)  # [K, f]
    sq = jnp.sum(rel * rel, axis=-1)
    dist = jnp.where(sq > 0, jnp.sqrt(jnp.where(sq > 0, sq, 1.0)), 0.0)
    near = jnp.min(jnp.where(inside, dist, jnp.inf), axis=0)  # [f]
    ok = jnp.isfinite(near)
    n = jnp.sum(ok)
    return jnp.where(n > 0, jnp.sum(jnp.where(ok, near, 0.0)) / jnp.maximum(n, 1), 0.0).astype(obs.dtype)
