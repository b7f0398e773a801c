"""TrajNet++ trajectory categories: Types I-IV of each agent
(trajnetplusplusdataset trajnetdataset/get_type.py, trajnetplusplustools interactions.py).

Shapes as in ``distribution`` (B agents, f observed and p future steps, K neighbours);
jitted, batched over agents; bad shapes raise a one-line ``DataError``.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from pfmap_jax.executables import cached_jit
from pfmap_jax.harness.checks import as_float, check_xy, need

TYPE_NAMES = {1: "static", 2: "linear", 3: "interacting", 4: "non-linear"}
"""TrajNet++ Types I-IV, by the integer ``trajectory_type`` returns."""


@cached_jit(static_argnames=("stride",))
def _type_flags(obs, fut, nbr_obs, nbr_obs_mask, nbr_fut, nbr_fut_mask, static_threshold,
                linear_threshold, inter_dist, inter_range, grp_dist, grp_std, stride):
    f, p = obs.shape[1], fut.shape[1]
    path = jnp.concatenate([obs, fut], axis=1)  # [B, T, 2]
    npath = jnp.concatenate([nbr_obs, nbr_fut], axis=2)  # [B, K, T, 2]
    nmask = jnp.concatenate([nbr_obs_mask, nbr_fut_mask], axis=2)  # [B, K, T]
    npath = jnp.where(nmask[..., None], npath, 0.0)

    def norm(v):
        return jnp.sqrt(jnp.sum(v * v, axis=-1))

    # Type I: first observed to last future position (get_type: scene[0][0] to scene[0][-1]).
    static = norm(path[:, -1] - path[:, 0]) < static_threshold
    # Type II: constant velocity from the last observed displacement, final error.
    cv_end = obs[:, -1] + p * (obs[:, -1] - obs[:, -2])
    linear = norm(cv_end - fut[:, -1]) < linear_threshold
    # Type III: frontal cone at the future frames t = f .. T-1, primary heading path[t] - path[t - stride].
    t = jnp.arange(f, f + p)
    back = jnp.maximum(t - stride, 0)
    vel = path[:, t] - path[:, back]  # [B, p, 2]
    heading = jnp.arctan2(vel[..., 1], vel[..., 0])  # [B, p]
    rel = npath[:, :, t] - path[:, None, t]  # [B, K, p, 2]
    bearing = jnp.arctan2(rel[..., 1], rel[..., 0])
    theta = jnp.mod((bearing - heading[:, None]) * (180.0 / math.pi), 360.0)  # [0, 360)
    dist = norm(rel)
    present = nmask[:, :, t]
    near = present & (dist < inter_dist)
    signed = jnp.where(theta > 180.0, theta - 360.0, theta)  # angle - range < 0: shift to (-180, 180]
    cone = jnp.any(near & (-inter_range < signed) & (signed <= inter_range), axis=(1, 2))
    # Type III, groups: beside (90 +- 45 or 270 +- 45 degrees, < inter_dist) at some future frame,
    # and over the whole window (every frame present) mean distance < grp_dist, std < grp_std.
    side = near & (((45.0 < theta) & (theta <= 135.0)) | ((225.0 < theta) & (theta <= 315.0)))
    side = jnp.any(side, axis=2)  # [B, K]
    d_all = norm(npath - path[:, None])  # [B, K, T]
    whole = jnp.all(nmask, axis=2)
    mean = d_all.mean(axis=2)
    std = jnp.sqrt(jnp.mean((d_all - mean[..., None]) ** 2, axis=2))
    group = jnp.any(side & whole & (mean < grp_dist) & (std < grp_std), axis=1)
    return static, linear, cone, group


def trajectory_type(obs, fut, nbr_obs, nbr_obs_mask, nbr_fut, nbr_fut_mask, *,
                    static_threshold: float = 1.0, linear_threshold: float = 1.0,
                    inter_dist_thresh: float = 5.0, inter_pos_range: float = 15.0,
                    groups: bool = True, grp_dist_thresh: float = 0.8, grp_std_thresh: float = 0.2,
                    stride: int = 3) -> jax.Array:
    """TrajNet++ category of each agent: 1 static, 2 linear, 3 interacting, 4 other non-linear.

    Args: obs [B, f, 2] (f >= 2), fut [B, p, 2]; nbr_obs [B, K, f, 2], nbr_obs_mask [B, K, f];
    nbr_fut [B, K, p, 2], nbr_fut_mask [B, K, p]. Returns [B] int32 (``TYPE_NAMES``).

    TrajNet++ ``get_type``'s rules, the first that holds deciding:
    1. static: first observed to last future position < static_threshold (1 m).
    2. linear: constant velocity (the last observed displacement, where TrajNet++ uses a Kalman
       filter) ends within linear_threshold (1 m) of the truth.
    3. interacting (``check_interaction``, 'pos'): a present neighbour closer than
       inter_dist_thresh (5 m) within (-15, 15] degrees of the heading path[t] - path[t - 3] at
       some future frame; with ``groups``, or a group member (``check_group``: beside the agent,
       mean distance < 0.8 m, std < 0.2 m over all frames).
    4. non-linear: none of the above."""
    obs, fut, nbr_obs, nbr_fut = (as_float(a) for a in (obs, fut, nbr_obs, nbr_fut))
    om, fm = jnp.asarray(nbr_obs_mask, bool), jnp.asarray(nbr_fut_mask, bool)
    check_xy(obs, 3, "trajectory_type obs", "[B, f, 2]")
    check_xy(fut, 3, "trajectory_type fut", "[B, p, 2]")
    b, f, _ = obs.shape
    p = fut.shape[1]
    need(f >= 2, f"trajectory_type: f = {f} observed steps; the constant-velocity rule needs f >= 2")
    need(p > 0, "trajectory_type: p = 0 future steps; need p >= 1")
    need(fut.shape[0] == b, f"trajectory_type: fut {tuple(fut.shape)} does not match obs {tuple(obs.shape)}")
    check_xy(nbr_obs, 4, "trajectory_type nbr_obs", "[B, K, f, 2]")
    kk = nbr_obs.shape[1]
    need(nbr_obs.shape == (b, kk, f, 2),
          f"trajectory_type: nbr_obs {tuple(nbr_obs.shape)} does not match obs {tuple(obs.shape)}")
    need(nbr_fut.shape == (b, kk, p, 2),
          f"trajectory_type: nbr_fut {tuple(nbr_fut.shape)} is not [B, K, p, 2] = {(b, kk, p, 2)}")
    need(om.shape == (b, kk, f), f"trajectory_type: nbr_obs_mask {tuple(om.shape)} is not [B, K, f] = {(b, kk, f)}")
    need(fm.shape == (b, kk, p), f"trajectory_type: nbr_fut_mask {tuple(fm.shape)} is not [B, K, p] = {(b, kk, p)}")
    need(int(stride) >= 1, f"trajectory_type: stride must be >= 1, got {stride}")
    dtype = jnp.result_type(obs, fut, nbr_obs, nbr_fut)
    static, linear, cone, group = _type_flags(
        obs.astype(dtype), fut.astype(dtype), nbr_obs.astype(dtype), om, nbr_fut.astype(dtype), fm,
        static_threshold, linear_threshold, inter_dist_thresh, inter_pos_range,
        grp_dist_thresh, grp_std_thresh, int(stride))
    interacting = (cone | group) if groups else cone
    return jnp.where(static, 1, jnp.where(linear, 2, jnp.where(interacting, 3, 4))).astype(jnp.int32)
