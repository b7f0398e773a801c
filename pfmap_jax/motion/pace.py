"""A polyline walked at a cumulative-distance profile (the timing of ``pfmap_plus``).

The paper's model walks its path at uniform arc length, so its speed comes from |D - start|
and no map term can move the timing. Here the position after step t is the point at arc
length ``s(t)`` (the speed model's distances) along the map's path. Past the path's end:

``stop``       (default) stay at the end: the map decides where the walk ends
``path``       continue along the path's last direction
``kinematic``  continue along the speed model's heading

A polyline with no length continues along the heading (``path``) or stays (``stop``).
"""
from __future__ import annotations

import jax.numpy as jnp

from pfmap_jax.grid import safe_norm

EXTEND_RULES = ("stop", "path", "kinematic")


def walk_at_profile(verts, s, head, extend: str = "stop"):
    """Points at arc lengths s along a polyline. verts [V, 2] (zero-length padding allowed),
    s [p] non-decreasing distances, head [2] unit heading -> [p, 2]. Differentiable in verts
    and s almost everywhere."""
    seg = verts[1:] - verts[:-1]
    ln = safe_norm(seg)  # [V-1]
    cum = jnp.concatenate([jnp.zeros(1, verts.dtype), jnp.cumsum(ln)])  # [V]
    total = cum[-1]
    idx = jnp.clip(jnp.searchsorted(cum, s, side="left"), 1, verts.shape[0] - 1)
    s0, s1 = cum[idx - 1], cum[idx]
    span = s1 - s0
    frac = jnp.clip(jnp.where(span > 0, (s - s0) / jnp.where(span > 0, span, 1.0), 1.0), 0.0, 1.0)
    inner = verts[idx - 1] + frac[:, None] * (verts[idx] - verts[idx - 1])
    if extend == "stop":
        beyond = jnp.broadcast_to(verts[-1], inner.shape)
    else:
        has = ln > 1e-9
        last = jnp.maximum(jnp.max(jnp.where(has, jnp.arange(ln.shape[0]), -1)), 0)
        d_path = jnp.where(jnp.any(has), seg[last] / jnp.maximum(ln[last], 1e-9), head)
        d_ext = head if extend == "kinematic" else d_path
        beyond = verts[-1] + (s - total)[:, None] * d_ext
    return jnp.where((s > total)[:, None], beyond, inner)
