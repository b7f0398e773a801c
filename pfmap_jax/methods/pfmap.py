"""The paper's full model as a method (factory ``pfmap``): options -> ``PFMap``.

Options are declared in ``methods.options`` (``pfmap methods --options``); the map sampler's
settings default to the scene's calibrated ``MAP_SAMPLER``. ``pfmap`` samples with
``PFMap.sample_local``; any deterministic model can use ``noisy_steps.step_sampler``."""
from __future__ import annotations

import jax.numpy as jnp

from pfmap_jax.data.database import build_database
from pfmap_jax.errors import DataError, check_choice
from pfmap_jax.matching.candidates import matcher_for
from pfmap_jax.methods.base import Context, Predictor
from pfmap_jax.methods.noisy_cv import VARIANTS
from pfmap_jax.methods.options import resolve
from pfmap_jax.models.pfmap import ModelConfig, PFMap, SamplerConfig, params_from_json
from pfmap_jax.params import ALL_TERMS, K_MAX, MapConfig, default_params


def model_from_context(ctx: Context, method: str = "pfmap", opts: dict | None = None) -> PFMap:
    """Build the full model the context asks for (database = the scene's training split, less
    ``ctx.exclude``) under the typed options ``opts`` (default: ``ctx.options`` checked as
    ``method``'s, ``options.resolve``)."""
    o = resolve(method, ctx.options) if opts is None else opts
    mcfg = MapConfig(
        horizon=ctx.window.pred_len,
        n_candidates=o["n_candidates"],
        terms=ALL_TERMS - o["terms_off"],
        normalise_destination=o["normalise_destination"],
        dcs_rule=o["dcs_rule"],
        dcs_steps=o["dcs_steps"],
        neighbour_region=o["neighbour_region"],
    )
    cfg = ModelConfig(
        map=mcfg,
        match_mode=o["match"],
        cand_speed_match=o["speed_match"],
        path_smoothing=o["smoothing"],
        cand_residual=o["residual"],
        cost_temperature=o["cost_temperature"],
    )
    params = params_from_json(ctx.params) if ctx.params else default_params()
    if o["cand_scale"] != 1.0:  # multiplies phi_c's candidate weights
        params = params._replace(cand_w=params.cand_w * o["cand_scale"])
    if o["dest_scale"] != 1.0:  # multiplies eq. 14's candidate weights ws_i (not wcs)
        params = params._replace(dest_w=params.dest_w.at[:K_MAX].multiply(o["dest_scale"]))
    if o["dest_w"] is not None:
        w = o["dest_w"]
        dest = jnp.zeros(K_MAX + 1).at[: len(w) - 1].set(jnp.asarray(w[:-1])).at[K_MAX].set(w[-1])
        params = params._replace(dest_w=dest)
    db = build_database(ctx.scene, ctx.window, exclude=frozenset(ctx.exclude))
    return PFMap(db, matcher_for(db), params, cfg, workers=o["workers"])


# The paper's model with the measured deviations chosen on the validation splits by
# experiments/select_plus.py (results/plus_selection.md): ``pfmap --set`` with these options;
# table 2 and the ablations report it beside the paper's model and ``pfmap_plus``.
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
# p = 12 (results/calibration.md, results/calibration.csv; tests/methods/test_samplers.py checks
# this table against the csv). None: every validation file, for ``pfmap predict``.
MAP_SAMPLER = {  # method -> scene -> (variant, tau, sigma_heading, sigma_speed)
    "pfmap": {
        "eth": ("walk", 0.03, 0.33, 0.45),
        "hotel": ("walk", 0.03, 0.5, 0.3),
        "univ": ("walk", 0.03, 0.22, 0.45),
        "zara1": ("walk", 0.03, 0.5, 0.45),
        "zara2": ("walk", 0.03, 0.5, 0.3),
        None: ("walk", 0.01, 0.5, 0.3),
    },
}


def sampler_from_context(method: str, ctx: Context, opts: dict | None = None) -> SamplerConfig:
    """``MAP_SAMPLER[method][ctx.scene]`` (None for a scene it does not know), overridden by
    the typed options ``noise`` (constant | walk), ``tau``, ``sigma_heading``, ``sigma_speed``
    (default: ``ctx.options`` checked as ``method``'s)."""
    table = MAP_SAMPLER[method]
    variant, tau, sh, ss = table.get(ctx.scene, table[None])
    opts = {k: v for k, v in (resolve(method, ctx.options) if opts is None else opts).items() if v is not None}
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
    opts = resolve(method, ctx.options)  # every option checked once, before anything is built
    model = model_from_context(ctx, method, opts)
    sampler = sampler_from_context(method, ctx, opts)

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

