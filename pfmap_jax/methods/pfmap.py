"""The full model as methods (factories ``pfmap``, ``pfmap_plus``): options -> ``PFMap``.

Options (``Context.options``, from ``pfmap evaluate --set KEY=VALUE``):
  ``terms_off``     comma list of map terms to switch off (ablation; see ``params.TERM_NAMES``)
  ``n_candidates``  candidates used by the map and eq. 14 (1..5; paper 3)
  ``match``         ``fast`` (paper's representatives + range search, default) or ``exact``
  ``dest_w``        comma list ws_1..ws_k,wcs replacing eq. 14's weights (figure 11 sweep)
  ``normalise_destination``  ``1`` (default reading) or ``0`` (the literal weighted sum)
  Measured deviations (off in ``pfmap``; ``pfmap_plus`` sets them, see PLUS_OPTIONS):
  ``smoothing``     ``none`` (cell-centre path) or ``shortcut`` (any-angle, path/smoothing.py)
  ``dcs_rule``      ``symmetric`` (paper reading of D_cs) or ``recent``; ``dcs_steps`` m
  ``speed_match``   ``1``: candidates rescaled to the query's speed
  ``residual``      ``1``: candidates as the query's CVM plus each match's own deviation
  ``cand_scale``    multiplies phi_c's candidate weights; ``dest_scale`` eq. 14's ws_i
  ``cost_temperature``  temperature of the weight -> cost transform
  Host execution (results identical whatever it is):
  ``workers``       threads that run the jitted chunks concurrently (default: every CPU)
  Map sampler (``predict(batch, samples=k)``; ``model`` docstring; calibrated ``MAP_SAMPLER``):
  ``tau``           Boltzmann temperature of the sampled walks (cost units)
  ``sigma_heading`` / ``sigma_speed``  destination noise (radians / log-distance)

The sampling hook: a method is a ``Predictor(local, sampler)``; ``sampler(batch, k, keys)``
returns (prediction, diagnostics, samples [B, k, p, 2]) in the agent frame
(``methods.base``). ``pfmap`` and ``pfmap_plus`` plug ``PFMap.sample_local`` in; a new
motion model replaces it by passing its own function with the same signature.
"""
from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from pfmap_jax.data.database import build_database
from pfmap_jax.errors import DataError, check_choice
from pfmap_jax.matching.candidates import matcher_for
from pfmap_jax.methods.base import Context, Predictor
from pfmap_jax.methods.noisy_cv import VARIANTS
from pfmap_jax.model import ModelConfig, PFMap, SamplerConfig, params_from_json
from pfmap_jax.params import ALL_TERMS, K_MAX, MapConfig, default_params


def model_from_context(ctx: Context, **overrides) -> PFMap:
    """Build the full model the context asks for (database = the scene's training split)."""
    opts = dict(ctx.options)
    opts.update(overrides)
    off = {t for t in str(opts.get("terms_off", "")).split(",") if t}
    if off - ALL_TERMS:
        raise DataError(f"unknown map terms {sorted(off - ALL_TERMS)}; known: {sorted(ALL_TERMS)}")
    mcfg = MapConfig(
        horizon=ctx.window.pred_len,
        n_candidates=int(opts.get("n_candidates", 3)),
        terms=ALL_TERMS - off,
        normalise_destination=str(opts.get("normalise_destination", "1")) == "1",
    )
    for key in ("linearity_rule", "dmin_reference", "obstacle_rule", "dcs_rule"):
        if key in opts:
            mcfg = dataclasses.replace(mcfg, **{key: str(opts[key])})
    if "dcs_steps" in opts:
        mcfg = dataclasses.replace(mcfg, dcs_steps=int(opts["dcs_steps"]))
    cfg = ModelConfig(
        map=mcfg,
        match_mode=str(opts.get("match", "fast")),
        cand_speed_match=str(opts.get("speed_match", "0")) == "1",
        path_smoothing=str(opts.get("smoothing", "none")),
        cand_residual=str(opts.get("residual", "0")) == "1",
        **({"cost_temperature": float(opts["cost_temperature"])} if "cost_temperature" in opts else {}),
    )
    params = params_from_json(ctx.params) if ctx.params else default_params()
    if "cand_scale" in opts:  # multiplies phi_c's candidate weights
        params = params._replace(cand_w=params.cand_w * float(opts["cand_scale"]))
    if "dest_scale" in opts:  # multiplies eq. 14's candidate weights ws_i (not wcs)
        params = params._replace(dest_w=params.dest_w.at[:K_MAX].multiply(float(opts["dest_scale"])))
    if "dest_w" in opts:
        w = [float(x) for x in str(opts["dest_w"]).split(",")]
        if len(w) < 2 or len(w) > K_MAX + 1:
            raise DataError("dest_w needs ws_1..ws_k and wcs (2 to 6 numbers)")
        dest = jnp.zeros(K_MAX + 1).at[: len(w) - 1].set(jnp.asarray(w[:-1])).at[K_MAX].set(w[-1])
        params = params._replace(dest_w=dest)
    workers = workers_option(opts)
    db = build_database(ctx.scene, ctx.window)
    return PFMap(db, matcher_for(db), params, cfg, workers=workers)


def workers_option(opts) -> int | None:
    """The ``workers`` option: a positive thread count, or None (every CPU) when absent."""
    if "workers" not in opts:
        return None
    try:
        n = int(str(opts["workers"]))
    except ValueError:
        n = 0
    if n < 1:
        raise DataError(f"workers must be a positive integer, got {opts['workers']!r}")
    return n


# pfmap_plus: the measured deviations, chosen on the validation splits by
# experiments/select_plus.py (see results/plus_selection.md and results/analysis.md).
PLUS_OPTIONS = (
    ("smoothing", "shortcut"),
    ("dcs_rule", "recent"),
    ("match", "exact"),
    ("dcs_steps", "1"),
    ("cand_scale", "0.25"),
    ("dest_scale", "0"),
    ("residual", "1"),
)


# The map sampler's (tau, sigma_heading, sigma_speed) per method and leave-one-out scene,
# chosen by experiments/calibrate_samplers.py on the validation KDE NLL of 20 samples at
# p = 12 (results/calibration.md, results/calibration.csv; tests/test_samplers.py checks
# this table against the csv). None: every validation file, for ``pfmap predict``.
MAP_SAMPLER = {  # method -> scene -> (variant, tau, sigma_heading, sigma_speed)
    "pfmap": {s: ("walk", 0.03, 0.15, 0.3) for s in ("eth", "hotel", "univ", "zara1", "zara2", None)},
    "pfmap_plus": {s: ("walk", 0.03, 0.15, 0.3) for s in ("eth", "hotel", "univ", "zara1", "zara2", None)},
}


def sampler_from_context(method: str, ctx: Context) -> SamplerConfig:
    """``MAP_SAMPLER[method][ctx.scene]`` (None for a scene it does not know), overridden by
    the options ``noise`` (constant | walk), ``tau``, ``sigma_heading``, ``sigma_speed``."""
    table = MAP_SAMPLER[method]
    variant, tau, sh, ss = table.get(ctx.scene, table[None])
    opts = dict(ctx.options)
    variant = str(opts.get("noise", variant))
    check_choice("noise", variant, VARIANTS)
    try:
        vals = [float(opts.get(n, v)) for n, v in (("tau", tau), ("sigma_heading", sh), ("sigma_speed", ss))]
    except ValueError as err:
        raise DataError(f"map sampler: {err}") from None
    if not all(0 <= v < float("inf") for v in vals) or vals[0] == 0:
        raise DataError(f"map sampler: tau must be finite and > 0, the sigmas finite and >= 0, got {vals}")
    return SamplerConfig(*(jnp.float32(v) for v in vals), walk=jnp.asarray(variant == "walk"))


def _predictor(method: str, ctx: Context) -> Predictor:
    model = model_from_context(ctx)
    sampler = sampler_from_context(method, ctx)

    def sample(batch, k, keys):
        traj, diag, samples, _ = model.sample_local(batch, k, keys, sampler)
        return traj, diag, samples

    note = (f"map sampler: noisy steps to the map's goal ({'walk' if bool(sampler.walk) else 'constant'}: "
            f"sigma_heading {float(sampler.sigma_heading):g} rad, sigma_speed {float(sampler.sigma_speed):g}), "
            f"Boltzmann paths at tau {float(sampler.tau):g}")
    return Predictor(model.forecast_local, sample, note)


def make_pfmap(ctx: Context) -> Predictor:
    """``pfmap``: the paper's full model, with its ``Diagnostics`` and the map sampler."""
    return _predictor("pfmap", ctx)


def make_pfmap_plus(ctx: Context) -> Predictor:
    """``pfmap_plus``: ``pfmap`` with ``PLUS_OPTIONS`` (the context's own options win)."""
    return _predictor("pfmap_plus", dataclasses.replace(ctx, options=PLUS_OPTIONS + tuple(ctx.options)))
