"""Velocity estimators of the speed model, robust to tracker noise.

A video tracker's positions carry a few centimetres of jitter; the last displacement
``obs[-1] - obs[-2]`` carries all of it (twice: both ends), and the heading and the speed
of every predicted step inherit it. The estimators here (``VELOCITY_RULES``), all in metres
per observed step, for one agent with explicit array arguments (vmap at the boundary):

``last``      the last displacement (exact on smooth tracks such as ETH/UCY's annotations).
``ls``        the least-squares slope of the last ``m`` steps (``m + 1`` positions).
``adaptive``  the least-squares slope over the window ``m`` (1 .. f - 1) that minimises the
              estimated squared error of the velocity: its noise variance from the track's
              own jitter plus ``bias`` times the lag error of a long window on a turning or
              accelerating track::

                  mse(m) = 2 sigma^2 * 12 / (n (n^2 - 1)) + bias * |a|^2 ((m - 1) / 2)^2,  n = m + 1

              ``sigma`` (per coordinate) from the third differences of the observed
              positions (``jitter``: for independent noise E[d3^2] = 20 sigma^2, and a
              smoothly walked track has third differences near 0), ``a`` the acceleration of
              a quadratic least-squares fit to the observed track, less its own noise
              (``acceleration``). A clean track (sigma ~ 0) keeps ``m = 1``, the last
              displacement; a jittery straight one takes the longest window. ``floor``
              (metres) is the jitter of a clean track's own motion, taken out in quadrature.

Every slope is measured at the window's own positions; the prediction still starts at the
last observed position (the estimators give a velocity, never a start). No NaN for any
finite input; a window with fewer than two seen positions has slope 0.
"""
from __future__ import annotations

import jax.numpy as jnp

from pfmap_jax.errors import DataError, check_choice
from pfmap_jax.motion.kinematics import blended_velocity, kinematic_profile, safe_norm, speed_profile

VELOCITY_RULES = ("last", "ls", "adaptive")


def ls_slope(pts, w):
    """Weighted least-squares slope per step of ``pts`` [n, 2] (index = time) with weights
    ``w`` [n] (0/1 masks): -> [2]; 0 when fewer than two positions have weight."""
    n = pts.shape[0]
    t = jnp.arange(n, dtype=pts.dtype)
    sw = jnp.maximum(jnp.sum(w), 1e-12)
    tb = jnp.sum(w * t) / sw
    xb = jnp.sum(w[:, None] * pts, 0) / sw
    dt = (t - tb) * w
    den = jnp.sum(dt * (t - tb))
    num = jnp.sum(dt[:, None] * (pts - xb), 0)
    return jnp.where(den > 1e-12, num / jnp.maximum(den, 1e-12), 0.0)


def slopes(obs, mask=None):
    """Least-squares slopes of the last m steps for m = 1 .. f - 1: obs [f, 2], mask [f]
    (None: all seen) -> [f - 1, 2] (row m - 1 is the window of m steps)."""
    f = obs.shape[0]
    w = jnp.ones(f, obs.dtype) if mask is None else mask.astype(obs.dtype)
    return jnp.stack([ls_slope(obs[f - m - 1:], w[f - m - 1:]) for m in range(1, f)])


def jitter(obs):
    """Per-coordinate noise level of a track from its third differences:
    ``sqrt(mean(d3^2) / 20)`` over both coordinates. obs [f, 2] (f >= 4) -> []."""
    d3 = obs[3:] - 3.0 * obs[2:-1] + 3.0 * obs[1:-2] - obs[:-3]
    return jnp.sqrt(jnp.mean(d3 * d3) / 20.0)


def acceleration(obs, sigma):
    """Squared acceleration |a|^2 (per step^2) of the quadratic least-squares fit to obs [f, 2],
    less the part its noise ``sigma`` explains (never below 0) -> []."""
    f = obs.shape[0]
    t = jnp.arange(f, dtype=obs.dtype) - (f - 1) / 2.0
    q = t * t - jnp.mean(t * t)  # orthogonal to 1 and t on the symmetric grid
    qq = jnp.sum(q * q)
    a = 2.0 * jnp.sum(q[:, None] * obs, 0) / qq  # [2]
    var = 4.0 * sigma * sigma / qq  # per coordinate
    return jnp.maximum(jnp.sum(a * a) - 2.0 * var, 0.0)


def window_mse(f: int, sigma, acc2, bias):
    """Estimated squared error [f - 1] of the slope of each window m = 1 .. f - 1."""
    m = jnp.arange(1, f, dtype=jnp.result_type(sigma))
    n = m + 1.0
    var = 2.0 * sigma * sigma * 12.0 / (n * (n * n - 1.0))
    lag = (m - 1.0) / 2.0
    return var + bias * acc2 * lag * lag


def adaptive_window(obs, bias, floor=0.0):
    """The window m (1 .. f - 1) the ``adaptive`` rule takes for obs [f, 2] -> [] int32;
    ``floor`` (metres) is the jitter a clean track shows from its own motion, taken out of
    the estimate in quadrature."""
    s = jitter(obs)
    sigma = jnp.sqrt(jnp.maximum(s * s - floor * floor, 0.0))
    mse = window_mse(obs.shape[0], sigma, acceleration(obs, sigma), bias)
    return jnp.argmin(mse).astype(jnp.int32) + 1


def velocity(obs, rule: str = "last", m: int = 3, bias=1.0, floor=0.0):
    """The agent's velocity (metres per step) from its observed track obs [f, 2] under ``rule``
    (``VELOCITY_RULES``; ``m``: the ``ls`` window, static; ``bias``, ``floor``: the
    ``adaptive`` lag weight and jitter floor, arrays or numbers) -> [2]."""
    if rule == "last":
        return obs[-1] - obs[-2]
    if rule == "ls":
        m = max(1, min(m, obs.shape[0] - 1))
        return ls_slope(obs[-m - 1:], jnp.ones(m + 1, obs.dtype))
    if rule == "adaptive":
        if obs.shape[0] < 4:
            return obs[-1] - obs[-2]
        k = adaptive_window(obs, bias, floor)
        return slopes(obs)[k - 1]
    raise ValueError(f"unknown velocity rule {rule!r}; choose from {', '.join(VELOCITY_RULES)}")


def with_velocity(obs, v):
    """obs [f, 2] with its second-last position moved so that the last displacement is ``v``
    (the last position, the start of the prediction, unchanged): kernels that read the
    last displacement (``kinematics.group_weights``, ``blended_velocity``) then read ``v``."""
    return obs.at[-2].set(obs[-1] - v)


def debiased_straightness(obs, m: int, sigma):
    """``kinematics.straightness`` with the noise ``sigma`` (per coordinate) taken out of every
    length: a segment's squared length is inflated by 4 sigma^2 on average, so each length is
    ``sqrt(max(|d|^2 - 4 sigma^2, 0))``. obs [f, 2] -> [] in [0, 1] (1 when nothing is left)."""
    m = min(m, obs.shape[0] - 1)
    seg = obs[-m - 1:]
    noise = 4.0 * sigma * sigma

    def length(d):
        return safe_norm(d) * jnp.sqrt(jnp.maximum(1.0 - noise / jnp.maximum(jnp.sum(d * d, -1), 1e-12), 0.0))

    path = jnp.sum(length(seg[1:] - seg[:-1]))
    chord = length(seg[-1] - seg[0])
    return jnp.where(path > 1e-6, jnp.minimum(chord / jnp.maximum(path, 1e-6), 1.0), 1.0)


def robust_profile(obs, v, decel, kappa, *, p: int, m: int = 7, debias: bool = False, sigma=None):
    """``kinematics.kinematic_profile`` (s [p], heading [2]) with, when ``debias``, the
    straightness measured net of the track's jitter (``debiased_straightness``; ``sigma``
    defaults to ``jitter(obs)``); without it, ``kinematic_profile`` itself."""
    if not debias or obs.shape[0] < 4:
        return kinematic_profile(obs, v, decel, kappa, p=p, m=m)
    sigma = jitter(obs) if sigma is None else sigma
    speed = safe_norm(v)
    head = jnp.where(speed > 1e-9, v / jnp.maximum(speed, 1e-9), jnp.array([1.0, 0.0], obs.dtype))
    u = speed_profile(speed, debiased_straightness(obs, m, sigma), decel, kappa, p)
    return jnp.cumsum(u), head


def check_velocity(rule: str, bias: float, floor: float) -> None:
    """One-line ``DataError`` for an unknown rule or a negative lag weight or floor."""
    check_choice("velocity", rule, VELOCITY_RULES)
    if not (bias >= 0 and floor >= 0):
        raise DataError(f"velocity_bias and jitter_floor must be >= 0, got {bias}, {floor}")


def speed_model(obs, nbrs, social, decel, kappa, *, p: int, straight_steps: int = 7, rule: str = "last",
                steps: int = 3, bias=1.0, floor=0.0, debias: bool = False):
    """The speed model of one agent: its velocity by ``rule`` (``velocity``), blended with its
    co-moving neighbours' last displacements when ``nbrs`` = (nbr [K, f, 2], nbr_mask [K, f])
    is given (``kinematics.blended_velocity`` with ``social`` = (w, sx, sv)), then
    ``robust_profile``. obs [f, 2] -> (s [p], heading [2])."""
    obs_v = obs if rule == "last" else with_velocity(obs, velocity(obs, rule, steps, bias, floor))
    v = blended_velocity(obs_v, nbrs[0], nbrs[1], *social) if nbrs is not None else obs_v[-1] - obs_v[-2]
    return robust_profile(obs, v, decel, kappa, p=p, m=straight_steps, debias=debias)
