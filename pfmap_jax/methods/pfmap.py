"""The paper's full model as a method (factory ``pfmap``): options -> ``PFMap``.

Options (``Context.options``, from ``pfmap evaluate --set KEY=VALUE``):
  ``terms_off``     comma list of map terms to switch off (ablation; see ``params.TERM_NAMES``)
  ``n_candidates``  candidates used by the map and eq. 14 (1..5; paper 3)
  ``match``         ``fast`` (paper's representatives + range search, default) or ``exact``
  ``dest_w``        comma list ws_1..ws_k,wcs replacing eq. 14's weights (figure 11 sweep)
  ``normalise_destination``  ``1`` (default reading) or ``0`` (the literal weighted sum)
  ``neighbour_region``  ``all`` (default: the K nearest anywhere, Table 2), ``centred`` or
                    ``ahead``: the map's neighbours and the personal distance d from METHOD.md
                    s.2's 7 m x 3.5 m rectangle (``maps.region``)
  Measured deviations (off by default; PLUS_OPTIONS sets the former ``pfmap_plus``'s):
  ``smoothing``     ``none`` (cell-centre path) or ``shortcut`` (any-angle, path/smoothing.py)
  ``dcs_rule``      ``symmetric`` (paper reading of D_cs) or ``recent``; ``dcs_steps`` m
  ``speed_match``   ``1``: candidates rescaled to the query's speed
  ``residual``      ``1``: candidates as the query's CVM plus each match's own deviation
  ``cand_scale``    multiplies phi_c's candidate weights; ``dest_scale`` eq. 14's ws_i
  ``cost_temperature``  temperature of the weight -> cost transform
  Host execution (results identical whatever it is):
  ``workers``       threads that run the jitted chunks concurrently (default: every CPU)
"""
from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from pfmap_jax.data.database import build_database
from pfmap_jax.errors import DataError
from pfmap_jax.matching.candidates import matcher_for
from pfmap_jax.methods.base import Context, Predictor
from pfmap_jax.model import ModelConfig, PFMap, params_from_json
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
    for key in ("linearity_rule", "dmin_reference", "obstacle_rule", "dcs_rule", "neighbour_region"):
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


# The former pfmap_plus (before issue 11's motion model, methods/plus.py): the measured
# deviations chosen on the validation splits by experiments/select_plus.py (see
# results/plus_selection.md); ``pfmap --set`` with these options reproduces it.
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

