"""The full model as methods (factories ``pfmap``, ``pfmap_plus``): options -> ``PFMap``.

Options (``Context.options``, from ``--set KEY=VALUE``) are declared in ``methods.options``
(``pfmap methods --options`` prints them): the map terms switched off, the number of
candidates, the matching mode, eq. 14's weights and readings of the paper's ambiguous rules,
and the measured deviations that ``pfmap_plus`` switches on (``PLUS_OPTIONS``); ``workers``
sets the threads of the jitted chunks (results identical whatever it is).
"""
from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from pfmap_jax.data.database import build_database
from pfmap_jax.matching.candidates import matcher_for
from pfmap_jax.methods.base import Context, Predictor
from pfmap_jax.methods.options import BY_KEY, resolve
from pfmap_jax.model import ModelConfig, PFMap, params_from_json
from pfmap_jax.params import ALL_TERMS, K_MAX, MapConfig, default_params


def model_from_context(ctx: Context, method: str = "pfmap") -> PFMap:
    """Build the full model the context asks for (database = the scene's training split, less
    ``ctx.exclude``); ``ctx.options`` are checked as ``method``'s (``options.resolve``)."""
    o = resolve(method, ctx.options)
    mcfg = MapConfig(
        horizon=ctx.window.pred_len,
        n_candidates=o["n_candidates"],
        terms=ALL_TERMS - o["terms_off"],
        normalise_destination=o["normalise_destination"],
        linearity_rule=o["linearity_rule"],
        dmin_reference=o["dmin_reference"],
        obstacle_rule=o["obstacle_rule"],
        dcs_rule=o["dcs_rule"],
        dcs_steps=o["dcs_steps"],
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


def workers_option(opts) -> int | None:
    """The ``workers`` option of a {key: value} dict: a positive thread count, or None (every CPU)."""
    if "workers" not in opts:
        return None
    return BY_KEY["workers"].parse(opts["workers"])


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


def make_pfmap(ctx: Context) -> Predictor:
    """``pfmap``: the paper's full model, with its ``Diagnostics``."""
    return Predictor(model_from_context(ctx).forecast_local)


def make_pfmap_plus(ctx: Context) -> Predictor:
    """``pfmap_plus``: ``pfmap`` with ``PLUS_OPTIONS`` (the context's own options win)."""
    ctx = dataclasses.replace(ctx, options=PLUS_OPTIONS + tuple(ctx.options))
    return Predictor(model_from_context(ctx, "pfmap_plus").forecast_local)
