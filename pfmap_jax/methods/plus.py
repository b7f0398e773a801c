"""``pfmap_plus`` (the map decides where and when; ``models.plus``) and ``kinematic`` (its speed
model alone), with their leave-one-scene-out parameter tables.

For a benchmark scene S the continuous values are S's row of ``PLUS_LOSO`` /
``KINEMATIC_LOSO``, chosen on S's validation split by ``experiments/select_motion.py``
(``results/motion_selection.csv``); with no scene (``pfmap predict``) the ``POOLED`` row, chosen
on every validation file, which never scores the benchmark. Selected at p = 12, used at both
horizons. The paper's model with the measured deviations is ``pfmap`` with ``PLUS_OPTIONS``.
The options (``--set``) are declared in ``methods.options`` (``pfmap methods --options``)."""
from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from pfmap_jax.data.database import build_database
from pfmap_jax.errors import DataError
from pfmap_jax.matching.candidates import candidates as match_candidates
from pfmap_jax.matching.candidates import matcher_for
from pfmap_jax.maps.memory import memory_params
from pfmap_jax.methods.base import Context, Predictor, local_predictor
from pfmap_jax.methods.mixture import MIX, mixture_note, mixture_sampler
from pfmap_jax.methods.noisy_steps import step_noise
from pfmap_jax.methods.options import resolve
from pfmap_jax.methods.velocity_table import velocity_defaults
from pfmap_jax.models.plus import (MotionConfig, MotionModel, MotionParams, kinematic_local,
                                    motion_map_config, motion_params, params_from_json)
from pfmap_jax.params import ALL_TERMS, default_params

CONTINUOUS = ("decel", "kappa", "social_w", "social_sx", "social_sv", "w_goal")
# pfmap_plus's own defaults of keys it shares with pfmap (methods.options holds pfmap's)
PLUS_DEFAULTS = (("smoothing", "shortcut"), ("neighbour_region", "centred"), ("cand_scale", "0"))
DETERMINISTIC = "deterministic: one trajectory per agent, no sampler"

# ---- written by experiments/select_motion.py (results/motion_selection.csv); do not edit by hand
PLUS_LOSO = {
    "eth": {"decel": 0.01, "kappa": 1.0, "social_w": 1.0, "social_sx": 1.5, "social_sv": 0.3, "w_goal": 16.0},
    "hotel": {"decel": 0.01, "kappa": 0.5, "social_w": 0.5, "social_sx": 1.5, "social_sv": 0.5, "w_goal": 16.0},
    "univ": {"decel": 0.005, "kappa": 2.0, "social_w": 1.0, "social_sx": 2.0, "social_sv": 0.3, "w_goal": 16.0},
    "zara1": {"decel": 0.01, "kappa": 1.0, "social_w": 0.5, "social_sx": 1.5, "social_sv": 0.5, "w_goal": 16.0},
    "zara2": {"decel": 0.01, "kappa": 1.0, "social_w": 0.5, "social_sx": 1.0, "social_sv": 0.5, "w_goal": 16.0},
}
PLUS_POOLED = {"decel": 0.01, "kappa": 1.0, "social_w": 1.0, "social_sx": 2.0, "social_sv": 0.3, "w_goal": 16.0}
KINEMATIC_LOSO = {
    "eth": {"decel": 0.01, "kappa": 1.5},
    "hotel": {"decel": 0.01, "kappa": 1.0},
    "univ": {"decel": 0.01, "kappa": 2.0},
    "zara1": {"decel": 0.01, "kappa": 1.5},
    "zara2": {"decel": 0.01, "kappa": 1.5},
}
KINEMATIC_POOLED = {"decel": 0.01, "kappa": 1.5}
# ---- end of the selected tables

MEMORY_KEYS = ("memory_w", "memory_density_w", "memory_goal_w")
# ---- written by experiments/select_memory.py (results/memory_selection.csv); do not edit by hand
MEMORY_LOSO = {
    "eth": {"memory_w": 0.0, "memory_density_w": 0.0, "memory_goal_w": 0.0},
    "hotel": {"memory_w": 0.0, "memory_density_w": 0.0, "memory_goal_w": 0.0},
    "univ": {"memory_w": 0.0, "memory_density_w": 0.0, "memory_goal_w": 0.0},
    "zara1": {"memory_w": 10.0, "memory_density_w": 10.0, "memory_goal_w": 0.3},
    "zara2": {"memory_w": 0.0, "memory_density_w": 0.0, "memory_goal_w": 0.3},
}
MEMORY_POOLED = {"memory_w": 0.0, "memory_density_w": 0.0, "memory_goal_w": 0.0}
# ---- end of the selected memory table


def table_row(table: dict, pooled: dict, scene: str | None) -> dict:
    """The values for ``scene``: its leave-one-scene-out row, or the pooled one (no scene)."""
    if scene is None:
        return dict(pooled)
    if scene not in table:
        raise DataError(f"no selected parameters for scene {scene!r}; known: {', '.join(sorted(table))}")
    return dict(table[scene])


def plus_options(ctx: Context) -> dict:
    """Typed options of ``pfmap_plus``: ``PLUS_DEFAULTS`` then the context's (``options.resolve``
    checks every key and value: one-line errors)."""
    return resolve("pfmap_plus", PLUS_DEFAULTS + velocity_defaults(ctx.scene) + tuple(ctx.options))


def plus_config(ctx: Context, opts: dict) -> MotionConfig:
    """The ``MotionConfig`` of ``pfmap_plus`` under the typed ``opts`` (``plus_options``)."""
    return MotionConfig(map=motion_map_config(ctx.window.pred_len, ALL_TERMS - opts["terms_off"],
                                              opts["neighbour_region"]),
                        goal=opts["goal"], extend=opts["extend"], smoothing=opts["smoothing"],
                        scale_grid=opts["grid_scaling"], group=opts["group"], **velocity_config(opts))


def velocity_config(opts: dict) -> dict:
    """The speed model's velocity fields of ``MotionConfig`` from typed options."""
    return {"velocity": opts["velocity"], "velocity_steps": opts["velocity_steps"],
            "velocity_bias": opts["velocity_bias"], "jitter_floor": opts["jitter_floor"],
            "jitter_debias": opts["jitter_debias"]}


def plus_params(ctx: Context, opts: dict) -> MotionParams:
    """The table's (or the ``--params`` file's) values, with the options' overrides."""
    if ctx.params:
        params = params_from_json(ctx.params)
    else:
        params = motion_params(**table_row(PLUS_LOSO, PLUS_POOLED, ctx.scene))
    over = {k: jnp.asarray(opts[k], jnp.float32) for k in CONTINUOUS if opts.get(k) is not None}
    params = params._replace(**over)
    paper = default_params().cand_w  # 30, 15, 10, then 30/c
    return params._replace(map=params.map._replace(cand_w=paper * opts["cand_scale"]))


def _candidate_source(ctx: Context, params: MotionParams, cfg: MotionConfig):
    """Residual exact-match candidates when phi_c has weight (else None: no database)."""
    if not cfg.map.on("candidates") or not bool(jnp.any(params.map.cand_w != 0)):
        return None
    db = build_database(ctx.scene, ctx.window, exclude=frozenset(ctx.exclude))
    m = matcher_for(db)
    k = cfg.map.n_candidates

    def fn(batch):  # exact_pruned: brute force's idx and res, certified (median of 5 side by side, whole test
        # splits: 0.78-0.91x its time on univ, zara1, zara2; 1.0x on hotel; 1.4x on eth's 181 queries)
        cand, mask, _, _ = match_candidates(batch, db, m, k, mode="exact_pruned", residual=True)
        return np.asarray(cand, np.float32), np.asarray(mask, bool)

    return fn


def memory_weights(ctx: Context, opts: dict):
    """The memory's ``MemoryParams`` for the context (its scene's ``MEMORY_LOSO`` row, the options'
    overrides), or None when the context has no memory or every weight is 0: then the model
    is exactly the one without memory."""
    if ctx.memory is None:
        return None
    row = table_row(MEMORY_LOSO, MEMORY_POOLED, ctx.scene)
    row.update({k: opts[k] for k in MEMORY_KEYS if opts.get(k) is not None})
    if not any(row[k] for k in MEMORY_KEYS):
        return None
    return memory_params(path_w=row["memory_w"], density_w=row["memory_density_w"], goal_w=row["memory_goal_w"])


def plus_model(ctx: Context, opts: dict | None = None) -> MotionModel:
    """The ``MotionModel`` a context asks for under the typed ``opts`` (default: ``plus_options``)."""
    opts = plus_options(ctx) if opts is None else opts
    cfg = plus_config(ctx, opts)
    params = plus_params(ctx, opts)
    mp = memory_weights(ctx, opts)
    return MotionModel(params, cfg, _candidate_source(ctx, params, cfg), workers=opts["workers"],
                       memory=None if mp is None else (ctx.memory, mp))


def sample_candidates(ctx: Context):
    """``(batch, m) -> (cand [B, m, p, 2], mask [B, m])``: the top-m matched futures in residual
    form (``mixture``), from the scene's training database, built on the first call (a
    deterministic run never builds it). The matching is ``simk``'s (fast, delta 2)."""
    state = {}

    def fn(batch, m):
        if "db" not in state:
            state["db"] = build_database(ctx.scene, ctx.window, exclude=frozenset(ctx.exclude))
            state["m"] = matcher_for(state["db"])
        cand, mask, _, _ = match_candidates(batch, state["db"], state["m"], m, mode="fast", residual=True)
        return np.asarray(cand, np.float32), np.asarray(mask, bool)

    return fn


def make_pfmap_plus(ctx: Context) -> Predictor:
    """``pfmap_plus``: the map decides where and when (``models.plus``), with its diagnostics;
    its samples are the mixture of ``methods.mixture``: a fraction ``mix`` of the top matched
    futures, the rest noisy steps around its own prediction (``noisy_steps``), with the scene's
    calibrated ``MIX`` and ``STEP_NOISE`` unless ``mix``/``noise``/``sigma_heading``/``sigma_speed`` say."""
    opts = plus_options(ctx)  # every option checked once, before anything is built
    local = plus_model(ctx, opts).forecast_local
    noise = step_noise("pfmap_plus", ctx.scene, opts)
    table = MIX["pfmap_plus"]
    mix = opts["mix"] if opts["mix"] is not None else table.get(ctx.scene, table[None])
    return Predictor(local, mixture_sampler(local, noise, mix, sample_candidates(ctx)), mixture_note(noise, mix))


def make_kinematic(ctx: Context) -> Predictor:
    """``kinematic``: the speed model of ``pfmap_plus`` alone, walked straight (no map, no
    neighbours); its own leave-one-scene-out (decel, kappa)."""
    opts = resolve("kinematic", velocity_defaults(ctx.scene) + tuple(ctx.options))
    row = table_row(KINEMATIC_LOSO, KINEMATIC_POOLED, ctx.scene)
    row.update({k: opts[k] for k in ("decel", "kappa") if opts[k] is not None})
    params = motion_params(decel=row["decel"], kappa=row["kappa"])
    cfg = dataclasses.replace(MotionConfig(map=motion_map_config(ctx.window.pred_len)), group=False,
                              **velocity_config(opts))
    return local_predictor(lambda b: kinematic_local(params, cfg, b), sampler_note=DETERMINISTIC, context=False)
