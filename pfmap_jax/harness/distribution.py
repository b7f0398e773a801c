"""Metrics of sampled predictions (issue 12): best-of-k, KDE likelihood, collisions, types.

Pure functions on arrays: NumPy or JAX in, JAX arrays out, jitted and batched over agents.
Shapes use one glossary:

    B  agents (rows of a batch)          k  samples per agent
    S  samples the KDE is built from     p  future steps (0.4 s each on ETH/UCY)
    f  observed steps                    K  neighbours (other agents) per agent

Positions are metres in one common frame. Nothing here depends on pandas or on the rest
of pfmap_jax; bad shapes and empty axes raise ``DataError`` with a one-line message.

The conventions, and the published code each one follows:

* ``min_of_k``: per agent, the ADE minimum and the FDE minimum over its k samples, taken
  independently (Trajectron++). ``MIN_OF_K_RULE`` and ``SGAN_MIN_NOTE`` are the lines the
  harness prints with every run.
* ``kde_nll``: Trajectron++ ``compute_kde_nll`` (trajectron/evaluation/evaluation.py):
  per agent and future step a Gaussian KDE of the S samples with Scott's bandwidth
  (``scipy.stats.gaussian_kde``), log-density of the true position clipped below at -20,
  mean over steps, negated. A degenerate kernel covariance gets the isotropic jitter
  described under ``KDE_MIN_VAR`` instead of SciPy's LinAlgError (Trajectron++ then
  reports NaN).
* ``collisions`` / ``col_pred_pairs``: TrajNet++ ``collision()`` (trajnetplusplustools
  metrics.py): radius 0.1 m, 3 points per segment, over the frames two paths have in common.
* ``trajectory_type``: TrajNet++ Types I-IV (trajnetplusplusdataset
  trajnetdataset/get_type.py, trajnetplusplustools interactions.py).
"""
from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from pfmap_jax.errors import DataError

# --------------------------------------------------------------------------- best of k

MIN_OF_K_RULE = (
    "min_ade_k / min_fde_k: per agent, the smallest ADE and the smallest FDE over its k "
    "samples, taken independently (they may come from different samples), then "
    "averaged over agents (the Trajectron++ convention)."
)
SGAN_MIN_NOTE = (
    "Social-GAN's evaluate_model (scripts/evaluate_model.py, evaluate_helper) takes one "
    "sample per scene instead: for each sequence of agents it sums every sample's error "
    "over the agents and keeps the sample with the smallest sum (ADE and FDE each pick "
    "their own sample), so its best-of-k is never below the per-agent one here; the two "
    "agree on single-agent scenes."
)


def _float(x) -> jax.Array:
    x = jnp.asarray(x)
    return x if jnp.issubdtype(x.dtype, jnp.floating) else x.astype(jnp.float32)


def _need(cond: bool, what: str) -> None:
    if not cond:
        raise DataError(what)


def _check_xy(x, ndim: int, name: str, shape: str) -> None:
    _need(x.ndim == ndim and x.shape[-1] == 2, f"{name}: expected shape {shape}, got {tuple(x.shape)}")


@jax.jit
def _min_of_k(samples, truth):
    d = samples - truth[:, None]
    err = jnp.sqrt(jnp.sum(d * d, axis=-1))  # [B, k, p]
    return err.mean(axis=-1).min(axis=-1), err[..., -1].min(axis=-1)


def min_of_k(samples, truth) -> tuple[jax.Array, jax.Array]:
    """Best-of-k displacement errors per agent.

    samples [B, k, p, 2], truth [B, p, 2] -> (min_ade [B], min_fde [B]): for each agent,
    min over j of mean_t |samples[b, j, t] - truth[b, t]|, and, independently, min over j
    of |samples[b, j, p-1] - truth[b, p-1]|. k = 1 gives the plain ADE / FDE.
    """
    samples, truth = _float(samples), _float(truth)
    _check_xy(samples, 4, "min_of_k samples", "[B, k, p, 2]")
    _check_xy(truth, 3, "min_of_k truth", "[B, p, 2]")
    b, k, p, _ = samples.shape
    _need(k > 0, "min_of_k: k = 0 samples per agent; need k >= 1")
    _need(p > 0, "min_of_k: p = 0 future steps; need p >= 1")
    _need(truth.shape == (b, p, 2), f"min_of_k: truth {tuple(truth.shape)} does not match samples {tuple(samples.shape)}")
    return _min_of_k(samples, truth)


# --------------------------------------------------------------------------- KDE NLL

LOG_PDF_LOWER = -20.0
"""Trajectron++'s ``log_pdf_lower_bound``: each step's log-density is clipped below here."""

KDE_MIN_VAR = 1e-4
"""Jitter rule of ``kde_nll``, in metres^2 (a 1 cm standard deviation).

Let C be SciPy's kernel covariance (sample covariance, ddof = 1, times the squared Scott
factor S^(-1/3) for d = 2) and lam its smallest eigenvalue. The kernel used is
C + max(0, KDE_MIN_VAR - lam) * I: nothing is added when every direction already has a
variance of at least 1e-4 m^2 (so the result is SciPy's to rounding), and otherwise just
enough isotropic variance to lift the smallest eigenvalue to 1e-4 m^2. That covers a
standing agent (all samples identical: kernel 1e-4 I), collinear samples (a singular C),
and near-singular ones (continuously: the jitter shrinks to 0 as lam reaches the floor).
S = 1 has no sample covariance; C is taken as 0, so the kernel is 1e-4 I around the
single sample. The floor is well below the kernel variances of a non-degenerate sampler
(a 5 cm sample spread with S = 20 gives 2.5e-3 * 20^(-1/3) = 9e-4 m^2), so in practice it
decides only the degenerate cases. It also bounds the best score: a standing agent whose
samples all sit on the truth gets nll = log(2 pi 1e-4) = -7.37 per step.
"""


def _kde_logpdf(pts, x, lower, min_var):
    """log of the Gaussian KDE of pts [S, 2] (Scott, plus the jitter rule) at x [2], clipped."""
    s = pts.shape[0]
    mean = pts.mean(axis=0)
    c = pts - mean  # [S, 2]
    if s > 1:
        scale = s ** (-1.0 / 3.0) / (s - 1)  # Scott factor^2 = S^(-2/(d+4)), d = 2
        a = jnp.sum(c[:, 0] * c[:, 0]) * scale
        bxy = jnp.sum(c[:, 0] * c[:, 1]) * scale
        cc = jnp.sum(c[:, 1] * c[:, 1]) * scale
    else:
        a = bxy = cc = jnp.zeros((), pts.dtype)
    half_tr = 0.5 * (a + cc)
    disc = jnp.sqrt(0.25 * (a - cc) ** 2 + bxy * bxy)
    lam_min = half_tr - disc
    jitter = jnp.maximum(min_var - lam_min, 0.0)
    a2, c2 = a + jitter, cc + jitter
    det = jnp.maximum(a2 * c2 - bxy * bxy, min_var * min_var)
    d = (x - mean) - c  # [S, 2]: x minus each sample
    q = (c2 * d[:, 0] ** 2 - 2.0 * bxy * d[:, 0] * d[:, 1] + a2 * d[:, 1] ** 2) / det
    q = jnp.maximum(q, 0.0)
    logpdf = (
        jax.scipy.special.logsumexp(-0.5 * q) - math.log(s) - math.log(2.0 * math.pi) - 0.5 * jnp.log(det)
    )
    return jnp.maximum(logpdf, lower)


@jax.jit
def _kde_nll(samples, truth, lower, min_var):
    per_step = jax.vmap(  # agents
        jax.vmap(_kde_logpdf, in_axes=(1, 0, None, None)),  # steps: samples[b] is [S, p, 2]
        in_axes=(0, 0, None, None),
    )(samples, truth, lower, min_var)  # [B, p]
    return -per_step.mean(axis=-1)


def kde_nll(samples, truth, *, lower: float = LOG_PDF_LOWER, min_var: float = KDE_MIN_VAR) -> jax.Array:
    """Trajectron++ KDE negative log-likelihood per agent.

    samples [B, S, p, 2], truth [B, p, 2] -> nll [B]. For agent b and step t, a Gaussian
    KDE of the S points samples[b, :, t] with SciPy's Scott bandwidth (kernel covariance
    = unweighted sample covariance, ddof = 1, times S^(-1/3)) is evaluated at truth[b, t];
    the log-density is clipped below at ``lower`` (-20); nll[b] = -(mean over t). The
    returned value is already negated per agent: Trajectron++'s reported ``nll_kde`` is
    the mean of nll over agents. Degenerate samples and S = 1 follow ``KDE_MIN_VAR``
    (``min_var`` m^2, > 0), never NaN or inf. Computed in the inputs' float dtype
    (float64 under ``jax.enable_x64``).
    """
    samples, truth = _float(samples), _float(truth)
    _check_xy(samples, 4, "kde_nll samples", "[B, S, p, 2]")
    _check_xy(truth, 3, "kde_nll truth", "[B, p, 2]")
    b, s, p, _ = samples.shape
    _need(s > 0, "kde_nll: S = 0 samples per agent; need S >= 1")
    _need(p > 0, "kde_nll: p = 0 future steps; need p >= 1")
    _need(truth.shape == (b, p, 2), f"kde_nll: truth {tuple(truth.shape)} does not match samples {tuple(samples.shape)}")
    _need(min_var > 0, f"kde_nll: min_var must be > 0 m^2, got {min_var}")
    dtype = jnp.result_type(samples, truth)
    return _kde_nll(samples.astype(dtype), truth.astype(dtype), jnp.asarray(lower, dtype), jnp.asarray(min_var, dtype))


# --------------------------------------------------------------------------- collisions

PERSON_RADIUS = 0.1  # metres: TrajNet++ collision(person_radius=0.1)
INTER_PARTS = 2  # TrajNet++ collision(inter_parts=2): 3 points per segment


@partial(jax.jit, static_argnames=("parts",))
def _collide(path, other, mask, radius, parts):
    """path, other [..., p, 2], mask [..., p] (same leading shape) -> [...] bool.

    TrajNet++: keep the frames where both paths exist (``path`` exists everywhere, ``other``
    where ``mask``), take consecutive entries of that list as segments, and compare
    ``parts + 1`` evenly spaced points of the two segments pairwise in order.
    """
    p = path.shape[-2]
    other = jnp.where(mask[..., None], other, 0.0)  # masked frames may hold NaN
    t = jnp.arange(p)
    idx = jnp.where(mask, t, p)
    after = lax.cummin(idx, axis=idx.ndim - 1, reverse=True)  # first common frame >= t
    nxt = jnp.concatenate([after[..., 1:], jnp.full(after.shape[:-1] + (1,), p, after.dtype)], axis=-1)
    seg = mask & (nxt < p)  # a segment from common frame t to the next common frame
    nxt = jnp.minimum(nxt, p - 1)[..., None]
    # The i-th points of the two segments differ by d0 + (d1 - d0) * i / parts, d0 and d1 the
    # offsets at the segment's two frames (np.linspace's points, to rounding): one gather.
    d0 = path - other
    d1 = jnp.take_along_axis(d0, nxt, axis=-2)
    lim = (2.0 * radius) ** 2
    hit = jnp.zeros(seg.shape, bool)
    for i in range(parts + 1):
        d = d1 if i == parts else d0 + (d1 - d0) * (i / parts)
        hit = hit | (jnp.sum(d * d, axis=-1) <= lim)
    return jnp.any(seg & hit, axis=-1)


def collisions(pred, others, others_mask, *, person_radius: float = PERSON_RADIUS,
               inter_parts: int = INTER_PARTS) -> jax.Array:
    """Which samples collide with some other agent, TrajNet++ style.

    pred [B, k, p, 2]: sample j of agent b, present at every future frame.
    others [B, K, p, 2] (the same others for every sample) or [B, k, K, p, 2] (per sample).
    others_mask [B, K, p] or [B, k, K, p] bool: other n exists at future frame t.
    Returns [B, k] bool: sample j of agent b collides with at least one of its K others.

    For each (sample, other) pair the frames both have in common are kept in order, each
    two consecutive kept frames form a segment (even across a gap in the other's track,
    as TrajNet++ does), ``inter_parts + 1`` evenly spaced points are placed on the sample's
    and on the other's segment, and the pair collides when some i-th point of one is within
    2 * person_radius (<=) of the i-th point of the other. A pair with fewer than two common
    frames never collides; K = 0 or an all-false mask gives False.

    ``col_gt`` (TrajNet++ Col-II): others = ground-truth futures of the neighbours seen in
    the observed frames, mask = present at that future frame. ``col_pred`` (Col-I): see
    ``col_pred_pairs``. Rates are means of the returned booleans.
    """
    pred, others = _float(pred), _float(others)
    mask = jnp.asarray(others_mask, bool)
    _check_xy(pred, 4, "collisions pred", "[B, k, p, 2]")
    b, k, p, _ = pred.shape
    _need(k > 0, "collisions: k = 0 samples per agent; need k >= 1")
    _need(p > 0, "collisions: p = 0 future steps; need p >= 1")
    _need(others.ndim in (4, 5) and others.shape[-1] == 2,
          f"collisions others: expected [B, K, p, 2] or [B, k, K, p, 2], got {tuple(others.shape)}")
    if others.ndim == 4:
        others = others[:, None]
    if mask.ndim == 3:
        mask = mask[:, None]
    kk = others.shape[2]
    _need(others.shape[0] == b and others.shape[1] in (1, k) and others.shape[3] == p,
          f"collisions: others {tuple(others.shape)} does not match pred {tuple(pred.shape)}")
    _need(mask.ndim == 4 and mask.shape[0] == b and mask.shape[1] in (1, k) and mask.shape[2:] == (kk, p),
          f"collisions: others_mask {tuple(np.shape(others_mask))} does not match others {tuple(others.shape)}")
    _need(int(inter_parts) >= 1, f"collisions: inter_parts must be >= 1, got {inter_parts}")
    dtype = jnp.result_type(pred, others)
    return _collisions(pred.astype(dtype), others.astype(dtype), mask, jnp.asarray(person_radius, dtype),
                       int(inter_parts))


@partial(jax.jit, static_argnames=("parts",))
def _collisions(pred, others, mask, radius, parts):
    """pred [B, k, p, 2], others [B, 1 or k, K, p, 2], mask [B, 1 or k, K, p] -> [B, k] bool.
    Broadcast inside the jit, so XLA fuses it rather than materialising [B, k, K, p, 2] copies."""
    b, k, p, _ = pred.shape
    full = (b, k, others.shape[2], p)
    path = jnp.broadcast_to(pred[:, :, None], full + (2,))
    other = jnp.broadcast_to(others, full + (2,))
    hit = _collide(path, other, jnp.broadcast_to(mask, full), radius, parts)  # [B, k, K]
    return jnp.any(hit, axis=-1)


def window_neighbours(window_id) -> tuple[np.ndarray, np.ndarray]:
    """The other rows of each row's window. window_id [B] int -> (idx [B, M] int, valid [B, M]
    bool), M = largest window size - 1 (0 when every window has one agent); idx is a row
    index where valid and 0 elsewhere. Host-side NumPy, no Python loop over agents."""
    wid = np.asarray(window_id)
    _need(wid.ndim == 1, f"window_id: expected shape [B], got {wid.shape}")
    _need(wid.size == 0 or np.issubdtype(wid.dtype, np.integer), f"window_id: expected integers, got {wid.dtype}")
    b = wid.shape[0]
    if b == 0:
        return np.zeros((0, 0), np.int64), np.zeros((0, 0), bool)
    order = np.argsort(wid, kind="stable")
    _, start, inverse, count = np.unique(wid[order], return_index=True, return_inverse=True, return_counts=True)
    m = int(count.max()) - 1
    pos = np.empty(b, np.int64)
    pos[order] = np.arange(b)  # row -> position in sorted order
    g0 = np.empty(b, np.int64)
    g0[order] = start[inverse]
    n = np.empty(b, np.int64)
    n[order] = count[inverse]
    rank = pos - g0  # position of the row inside its window
    slot = np.arange(m)[None, :]
    valid = slot < (n - 1)[:, None]
    sorted_pos = g0[:, None] + slot + (slot >= rank[:, None])
    idx = np.where(valid, order[np.minimum(sorted_pos, b - 1)], 0)
    return idx, valid


def col_pred_pairs(window_id, pred, *, person_radius: float = PERSON_RADIUS,
                   inter_parts: int = INTER_PARTS) -> jax.Array:
    """TrajNet++ Col-I: collisions of each agent's samples with the other agents' predictions.

    window_id [B] int (agents of one window share scene and start frame), pred [B, k, p, 2]
    -> [B, k] bool. The others of agent b are the other rows with the same window id; sample
    j of b is paired with sample j of each of them (TrajNet++: prediction_number j of all
    agents forms one predicted scene). Predictions exist at every future frame, so every
    frame is common. Memory: B * M * k * p * 2 floats, M = largest window size - 1; chunk the
    rows by window when that is too large.
    """
    pred = _float(pred)
    _check_xy(pred, 4, "col_pred_pairs pred", "[B, k, p, 2]")
    idx, valid = window_neighbours(window_id)
    _need(idx.shape[0] == pred.shape[0], f"col_pred_pairs: window_id has {idx.shape[0]} rows, pred {pred.shape[0]}")
    b, k, p, _ = pred.shape
    others = jnp.take(pred, jnp.asarray(idx.reshape(-1), jnp.int32), axis=0).reshape((b, idx.shape[1], k, p, 2))
    others = jnp.swapaxes(others, 1, 2)  # [B, k, M, p, 2]
    mask = jnp.broadcast_to(jnp.asarray(valid)[:, :, None], (b, idx.shape[1], p))  # [B, M, p]
    return collisions(pred, others, mask, person_radius=person_radius, inter_parts=inter_parts)


# --------------------------------------------------------------------------- TrajNet++ types

TYPE_NAMES = {1: "static", 2: "linear", 3: "interacting", 4: "non-linear"}
"""TrajNet++ Types I-IV, by the integer ``trajectory_type`` returns."""


@partial(jax.jit, static_argnames=("stride",))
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

    obs [B, f, 2] (f >= 2), fut [B, p, 2] (p >= 1): the agent's observed and true future
    positions, complete. nbr_obs [B, K, f, 2] with nbr_obs_mask [B, K, f], nbr_fut
    [B, K, p, 2] with nbr_fut_mask [B, K, p]: the neighbours' positions and presence (the
    masks play the part of TrajNet++'s NaNs). Returns [B] int32; names in ``TYPE_NAMES``.

    The rules of TrajNet++ ``get_type`` (trajnetplusplusdataset trajnetdataset/get_type.py),
    checked in this order, the first that holds deciding (an if/elif chain):

    1. static: |first observed position - last future position| < static_threshold (1 m).
    2. linear: a constant-velocity extrapolation ends within linear_threshold (1 m) of the
       last true position. TrajNet++ extrapolates with a Kalman filter (trajnetplusplustools
       kalman.py: EM-fitted, smoothed over the observation, 5 sampled rollouts averaged);
       here the velocity is the last observed displacement obs[-1] - obs[-2], unsmoothed.
       The 1 m is issue 12's and the original get_type's; trajnetplusplusdataset's current
       convert.py defaults --linear_threshold to 0.5 m.
    3. interacting (trajnetplusplustools interactions.py ``check_interaction``, choice
       'pos', obs_len = f): at some future frame t, a present neighbour is closer than
       inter_dist_thresh (5 m) and its bearing from the agent lies in (-15, 15] degrees
       of the agent's heading path[t] - path[t - stride] (stride 3 frames; t - stride is
       clamped to the first observed frame when f < stride). With ``groups`` (TrajNet++
       does this too: get_type's ``or np.any(group(...))``), also interacting when some
       neighbour is a group member (``check_group``): beside the agent (bearing in
       (45, 135] or (225, 315] degrees, closer than 5 m) at some future frame, and present
       at every frame of the window with mean distance < grp_dist_thresh (0.8 m) and
       standard deviation (ddof 0) < grp_std_thresh (0.2 m) over all f + p frames.
    4. non-linear: none of the above.
    """
    obs, fut, nbr_obs, nbr_fut = (_float(a) for a in (obs, fut, nbr_obs, nbr_fut))
    om, fm = jnp.asarray(nbr_obs_mask, bool), jnp.asarray(nbr_fut_mask, bool)
    _check_xy(obs, 3, "trajectory_type obs", "[B, f, 2]")
    _check_xy(fut, 3, "trajectory_type fut", "[B, p, 2]")
    b, f, _ = obs.shape
    p = fut.shape[1]
    _need(f >= 2, f"trajectory_type: f = {f} observed steps; the constant-velocity rule needs f >= 2")
    _need(p > 0, "trajectory_type: p = 0 future steps; need p >= 1")
    _need(fut.shape[0] == b, f"trajectory_type: fut {tuple(fut.shape)} does not match obs {tuple(obs.shape)}")
    _check_xy(nbr_obs, 4, "trajectory_type nbr_obs", "[B, K, f, 2]")
    kk = nbr_obs.shape[1]
    _need(nbr_obs.shape == (b, kk, f, 2),
          f"trajectory_type: nbr_obs {tuple(nbr_obs.shape)} does not match obs {tuple(obs.shape)}")
    _need(nbr_fut.shape == (b, kk, p, 2),
          f"trajectory_type: nbr_fut {tuple(nbr_fut.shape)} is not [B, K, p, 2] = {(b, kk, p, 2)}")
    _need(om.shape == (b, kk, f), f"trajectory_type: nbr_obs_mask {tuple(om.shape)} is not [B, K, f] = {(b, kk, f)}")
    _need(fm.shape == (b, kk, p), f"trajectory_type: nbr_fut_mask {tuple(fm.shape)} is not [B, K, p] = {(b, kk, p)}")
    _need(int(stride) >= 1, f"trajectory_type: stride must be >= 1, got {stride}")
    dtype = jnp.result_type(obs, fut, nbr_obs, nbr_fut)
    static, linear, cone, group = _type_flags(
        obs.astype(dtype), fut.astype(dtype), nbr_obs.astype(dtype), om, nbr_fut.astype(dtype), fm,
        static_threshold, linear_threshold, inter_dist_thresh, inter_pos_range,
        grp_dist_thresh, grp_std_thresh, int(stride))
    interacting = (cone | group) if groups else cone
    return jnp.where(static, 1, jnp.where(linear, 2, jnp.where(interacting, 3, 4))).astype(jnp.int32)
