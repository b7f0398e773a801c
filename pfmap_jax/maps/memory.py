"""Scene memory: what history tracks of the same site say about where and how people walk,
as world-frame layers read bilinearly.

Layers (``MemoryLayers``, on a world grid of ``cell`` metres covering the memory's points):

``hist``     [Hm, Wm, 8] the heading histogram: per cell, the number of moving points whose
             step heading falls in each of 8 bins of 45 deg (bin b centred on b * 45 deg)
``density``  [Hm, Wm] points per cell (every point, moving or not)
``speed``    [Hm, Wm] mean speed of the moving points, metres per step

Points are splatted bilinearly into the four nearest cell centres and read back bilinearly,
so a layer is continuous in the query position. A point's step is its displacement to the
same agent's next position one frame step later (``frame_step``); a point moving less than
``min_speed`` metres per step counts for density only.

``flow_heading`` is the direction term the speed model reads: at a world position, the mean
direction of the memory's moving points whose heading agrees with the agent's (within 90
deg, weighted by ``cos``), with a confidence ``n / (n + n0)`` from their count ``n``.

The terms of ``pfmap_plus`` (``models.plus``), weighted by ``MemoryParams``; the layers stay
in the world frame (``device_layers``: built on the host once per site) and every agent's
grid reads them through its own origin and rotation (``MemoryInput``, batched):

* ``memory_goal``: the goal centre D walks ``s(p)`` metres from x_f along the memory's
  agreeing flow (``flow_rollout`` with weight ``goal_w``) instead of the straight line;
* ``cell_factor``: each cell's entering cost is divided by
  ``1 + path_w c_dir + density_w c_den``, ``c_dir = n / (n + n0)`` from the cos-weighted count
  ``n`` of memory points there heading the agent's way, ``c_den = m / (m + n0)`` from the
  count ``m`` of every point (where people walk or stand): paths prefer the memory's lanes.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pfmap_jax.errors import DataError
from pfmap_jax.grid import safe_norm

N_BINS = 8
BIN_DIRS = np.stack([np.cos(np.arange(N_BINS) * 2 * np.pi / N_BINS),
                     np.sin(np.arange(N_BINS) * 2 * np.pi / N_BINS)], -1).astype(np.float32)  # [8, 2]


class MemoryLayers(NamedTuple):
    """World-frame layers of one site's memory (arrays; leading axes y then x)."""

    lo: np.ndarray  # [2] world (x, y) of cell (0, 0)'s centre
    cell: np.ndarray  # [] metres
    hist: np.ndarray  # [Hm, Wm, 8]
    density: np.ndarray  # [Hm, Wm]
    speed: np.ndarray  # [Hm, Wm]


def _steps(df, frame_step: int):
    """(xy [n, 2], step [n, 2] or NaN where the agent is not seen one frame step later)."""
    d = df.sort_values(["agent_id", "frame"], kind="stable")
    xy = d[["x", "y"]].to_numpy(np.float64)
    f = d["frame"].to_numpy()
    a = d["agent_id"].to_numpy()
    step = np.full_like(xy, np.nan)
    nxt = (a[1:] == a[:-1]) & (f[1:] - f[:-1] == frame_step)
    step[:-1][nxt] = xy[1:][nxt] - xy[:-1][nxt]
    return xy, step


def _splat(lo, cell, shape, xy, vals):
    """Bilinear splat of vals [n, c] at xy [n, 2] onto a [Hm, Wm, c] grid."""
    out = np.zeros(shape + (vals.shape[1],))
    g = (xy - lo) / cell
    j0, i0 = np.floor(g[:, 0]).astype(int), np.floor(g[:, 1]).astype(int)
    fx, fy = g[:, 0] - j0, g[:, 1] - i0
    for di, dj, w in ((0, 0, (1 - fy) * (1 - fx)), (0, 1, (1 - fy) * fx), (1, 0, fy * (1 - fx)), (1, 1, fy * fx)):
        i, j = i0 + di, j0 + dj
        ok = (i >= 0) & (i < shape[0]) & (j >= 0) & (j < shape[1])
        np.add.at(out, (i[ok], j[ok]), vals[ok] * w[ok, None])
    return out


def build_layers(frames, frame_step, cell: float = 0.5, min_speed: float = 0.05,
                 margin: float = 2.0) -> MemoryLayers:
    """The layers of a memory from track tables ``frames`` (DataFrames frame, agent_id, x, y,
    all at the model's 0.4 s step, frame numbers ``frame_step`` apart: one int for every
    table, or one per table). One-line ``DataError`` when the tables hold no point."""
    steps = [frame_step] * len(frames) if np.ndim(frame_step) == 0 else list(frame_step)
    xy, step = zip(*(_steps(df, fs) for df, fs in zip(frames, steps))) if frames else ((), ())
    xy = np.concatenate(xy) if xy else np.zeros((0, 2))
    step = np.concatenate(step) if step else np.zeros((0, 2))
    if len(xy) == 0:
        raise DataError("the memory holds no track point")
    lo = xy.min(0) - margin
    hi = xy.max(0) + margin
    Wm, Hm = (np.ceil((hi - lo) / cell).astype(int) + 1).tolist()
    speed = np.linalg.norm(np.nan_to_num(step), axis=-1)
    moving = np.isfinite(step[:, 0]) & (speed >= min_speed)
    ang = np.arctan2(step[:, 1], step[:, 0])
    b = np.mod(np.round(np.nan_to_num(ang) / (2 * np.pi / N_BINS)).astype(int), N_BINS)
    onehot = np.zeros((len(xy), N_BINS))
    onehot[np.flatnonzero(moving), b[moving]] = 1.0
    vals = np.concatenate([onehot, np.ones((len(xy), 1)), (speed * moving)[:, None]], -1)
    grid = _splat(lo, cell, (Hm, Wm), xy, vals)
    hist, density, ssum = grid[..., :N_BINS], grid[..., N_BINS], grid[..., N_BINS + 1]
    nmov = hist.sum(-1)
    mean_speed = np.where(nmov > 1e-9, ssum / np.maximum(nmov, 1e-9), 0.0)
    f32 = lambda a: np.asarray(a, np.float32)  # noqa: E731
    return MemoryLayers(f32(lo), f32(cell), f32(hist), f32(density), f32(mean_speed))


def read(layer, lo, cell, xy):
    """Bilinear read of ``layer`` [Hm, Wm, ...] at world points xy [..., 2] (0 outside)."""
    layer = jnp.asarray(layer)
    Hm, Wm = layer.shape[0], layer.shape[1]
    g = (xy - lo) / cell
    j0, i0 = jnp.floor(g[..., 0]), jnp.floor(g[..., 1])
    fx, fy = g[..., 0] - j0, g[..., 1] - i0
    j0, i0 = j0.astype(jnp.int32), i0.astype(jnp.int32)
    out = 0.0
    for di, dj, w in ((0, 0, (1 - fy) * (1 - fx)), (0, 1, (1 - fy) * fx), (1, 0, fy * (1 - fx)), (1, 1, fy * fx)):
        i, j = i0 + di, j0 + dj
        ok = (i >= 0) & (i < Hm) & (j >= 0) & (j < Wm)
        v = layer[jnp.clip(i, 0, Hm - 1), jnp.clip(j, 0, Wm - 1)]
        wk = jnp.where(ok, w, 0.0)
        out = out + v * wk.reshape(wk.shape + (1,) * (v.ndim - wk.ndim))
    return out


def flow_heading(mem: MemoryLayers, xy, heading, n0=2.0):
    """The memory's agreeing flow at world point xy [2] for an agent heading [2] (unit):
    -> (unit direction [2], confidence [] in [0, 1)); direction = heading where the memory
    holds no agreeing point."""
    h = read(mem.hist, mem.lo, mem.cell, xy)  # [8]
    dirs = jnp.asarray(BIN_DIRS, h.dtype)
    agree = jnp.maximum(dirs @ heading, 0.0)  # [8] cos of the angle, 0 beyond 90 deg
    w = h * agree
    v = w @ dirs
    n = jnp.sum(w)
    norm = safe_norm(v)
    d = jnp.where(norm > 1e-9, v / jnp.maximum(norm, 1e-9), heading)
    return d, n / (n + n0)


def flow_rollout(mem: MemoryLayers, x0, heading, s, w):
    """The speed model's walk bent by the memory's flow: from x0 [2] (world) with unit
    ``heading`` [2], step j walks ``s_j - s_{j-1}`` along ``h_j = unit(h_{j-1} + w c_j d_j)``,
    (d_j, c_j) the ``flow_heading`` at the previous position. -> (positions [p, 2], final
    heading [2]); w = 0 is the straight walk ``x0 + s_j heading``."""
    u = jnp.diff(s, prepend=jnp.zeros((1,), s.dtype))

    def step(carry, uj):
        x, h = carry
        d, c = flow_heading(mem, x, h)
        g = h + w * c * d
        n = safe_norm(g)
        h2 = jnp.where(n > 1e-9, g / jnp.maximum(n, 1e-9), h)
        x2 = x + uj * h2
        return (x2, h2), x2

    (_, hp), xs = jax.lax.scan(step, (x0, heading), u)
    return xs, hp


def check_covers(mem: MemoryLayers, xy, name: str = "memory") -> float:
    """Share of the world points xy [n, 2] with memory density at them; a one-line
    ``DataError`` when none is covered (a memory of another site, or other coordinates)."""
    dens = np.asarray(read(jnp.asarray(mem.density), mem.lo, mem.cell, jnp.asarray(xy, jnp.float32)))
    share = float(np.mean(dens > 0)) if len(xy) else 0.0
    if share == 0.0:
        raise DataError(f"{name} covers none of the input's positions (another site, or other coordinates?)")
    return share


N0 = 2.0  # memory points at which a confidence reaches 1/2


class MemoryParams(NamedTuple):
    """Weights of the memory terms of ``pfmap_plus`` (array leaves, shape ``[]``; all 0: the
    terms do nothing, but ``models.plus`` runs them only when a memory is given)."""

    path_w: jax.Array  # []  direction term of the cell cost (lanes heading the agent's way)
    density_w: jax.Array  # []  density term of the cell cost (where people are)
    goal_w: jax.Array  # []  the goal centre's bend along the agreeing flow


def memory_params(path_w=0.0, density_w=0.0, goal_w=0.0, dtype=jnp.float32) -> MemoryParams:
    """A ``MemoryParams`` from numbers."""
    return MemoryParams(*(jnp.asarray(x, dtype) for x in (path_w, density_w, goal_w)))


class MemoryInput(NamedTuple):
    """What the memory terms of a batch read: the site's world layers (no batch axis) and each
    query's agent frame (``Batch.origin`` [B, 2], ``Batch.rotation`` [B, 2, 2])."""

    layers: MemoryLayers
    params: MemoryParams
    origin: jax.Array
    rotation: jax.Array


def device_layers(mem: MemoryLayers) -> MemoryLayers:
    """The layers as float32 JAX arrays (once per site; every batch reads the same buffers)."""
    return MemoryLayers(*(jnp.asarray(a, jnp.float32) for a in mem))


def memory_goal(layers: MemoryLayers, mp: MemoryParams, origin, rotation, x_f, heading, s):
    """The goal centre of one query (agent frame): x_f [2] walked ``s`` [p] along the memory's
    flow from the agent heading [2] with weight ``mp.goal_w``. -> D [2]."""
    xw = rotation @ x_f + origin
    xs, _ = flow_rollout(layers, xw, rotation @ heading, s, mp.goal_w)
    return rotation.T @ (xs[-1] - origin)


def cell_factor(layers: MemoryLayers, mp: MemoryParams, origin, rotation, centres, heading):
    """The memory's divisor of one query's cell costs: centres [H, W, 2] (agent frame, metres)
    and the agent heading [2] -> ``1 / (1 + path_w c_dir + density_w c_den)`` [H, W]."""
    world = centres @ rotation.T + origin
    hw = rotation @ heading
    h = read(layers.hist, layers.lo, layers.cell, world)  # [H, W, 8]
    agree = jnp.maximum(jnp.asarray(BIN_DIRS, h.dtype) @ hw, 0.0)  # [8]
    n = h @ agree
    m = read(layers.density, layers.lo, layers.cell, world)
    return 1.0 / (1.0 + mp.path_w * n / (n + N0) + mp.density_w * m / (m + N0))
