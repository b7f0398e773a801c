"""Metrics of sampled predictions: best-of-k and the KDE likelihood. Jitted, batched over agents.

Shapes (shared with ``collisions`` and ``categories``): B agents, k samples, S samples of the
KDE, f observed and p future steps, K others. Bad shapes raise a one-line ``DataError``.
``min_of_k`` follows Trajectron++ (ADE and FDE minima taken independently); ``kde_nll``
follows Trajectron++'s ``compute_kde_nll`` (Scott's bandwidth, log-density clipped at -20),
with the jitter of ``KDE_MIN_VAR`` where SciPy would raise."""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from pfmap_jax.executables import cached_jit
from pfmap_jax.harness.checks import as_float, check_xy, need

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



@cached_jit
def _min_of_k(samples, truth):
    d = samples - truth[:, None]
    err = jnp.sqrt(jnp.sum(d * d, axis=-1))  # [B, k, p]
    return err.mean(axis=-1).min(axis=-1), err[..., -1].min(axis=-1)


def min_of_k(samples, truth) -> tuple[jax.Array, jax.Array]:
    """Best-of-k errors: samples [B, k, p, 2], truth [B, p, 2] -> (min_ade [B], min_fde [B]), each
    its own minimum over the k samples."""
    samples, truth = as_float(samples), as_float(truth)
    check_xy(samples, 4, "min_of_k samples", "[B, k, p, 2]")
    check_xy(truth, 3, "min_of_k truth", "[B, p, 2]")
    b, k, p, _ = samples.shape
    need(k > 0, "min_of_k: k = 0 samples per agent; need k >= 1")
    need(p > 0, "min_of_k: p = 0 future steps; need p >= 1")
    need(truth.shape == (b, p, 2), f"min_of_k: truth {tuple(truth.shape)} does not match samples {tuple(samples.shape)}")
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


@cached_jit
def _kde_nll(samples, truth, lower, min_var):
    per_step = jax.vmap(  # agents
        jax.vmap(_kde_logpdf, in_axes=(1, 0, None, None)),  # steps: samples[b] is [S, p, 2]
        in_axes=(0, 0, None, None),
    )(samples, truth, lower, min_var)  # [B, p]
    return -per_step.mean(axis=-1)


def kde_nll(samples, truth, *, lower: float = LOG_PDF_LOWER, min_var: float = KDE_MIN_VAR) -> jax.Array:
    """Trajectron++ KDE negative log-likelihood: samples [B, S, p, 2], truth [B, p, 2] -> nll [B].

    Per agent and step a Gaussian KDE of the S points (Scott: sample covariance, ddof 1, times
    S^(-1/3)) at the truth, log-density clipped at ``lower``, negated mean over steps. Degenerate
    samples and S = 1 use ``min_var`` (``KDE_MIN_VAR``): never NaN or inf."""
    samples, truth = as_float(samples), as_float(truth)
    check_xy(samples, 4, "kde_nll samples", "[B, S, p, 2]")
    check_xy(truth, 3, "kde_nll truth", "[B, p, 2]")
    b, s, p, _ = samples.shape
    need(s > 0, "kde_nll: S = 0 samples per agent; need S >= 1")
    need(p > 0, "kde_nll: p = 0 future steps; need p >= 1")
    need(truth.shape == (b, p, 2), f"kde_nll: truth {tuple(truth.shape)} does not match samples {tuple(samples.shape)}")
    need(min_var > 0, f"kde_nll: min_var must be > 0 m^2, got {min_var}")
    dtype = jnp.result_type(samples, truth)
    return _kde_nll(samples.astype(dtype), truth.astype(dtype), jnp.asarray(lower, dtype), jnp.asarray(min_var, dtype))



@cached_jit
def _kde_density(samples, x, lower, min_var):
    logpdf = jax.vmap(  # steps
        jax.vmap(_kde_logpdf, in_axes=(None, 0, None, None)),  # points x
        in_axes=(1, None, None, None),
    )(samples, x, lower, min_var)  # [p, M]
    return jnp.exp(logpdf).mean(axis=0)


def kde_density(samples, x, *, min_var: float = KDE_MIN_VAR) -> jax.Array:
    """The mean over the p steps of ``kde_nll``'s per-step KDE densities: samples [S, p, 2],
    x [M, 2] -> [M] (1 / m^2), for ``pfmap show --samples``."""
    samples, x = as_float(samples), as_float(x)
    check_xy(samples, 3, "kde_density samples", "[S, p, 2]")
    check_xy(x, 2, "kde_density points", "[M, 2]")
    need(samples.shape[0] > 0 and samples.shape[1] > 0, "kde_density: need S >= 1 samples of p >= 1 steps")
    need(min_var > 0, f"kde_density: min_var must be > 0 m^2, got {min_var}")
    dtype = jnp.result_type(samples, x)
    return _kde_density(samples.astype(dtype), x.astype(dtype), jnp.asarray(-jnp.inf, dtype),
                        jnp.asarray(min_var, dtype))
