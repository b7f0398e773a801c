"""``pfmap_plus``'s continuous parameters (``MotionParams``) and their JSON files.

``motion_model`` re-exports every name here; the model, its tuning
(``experiments/tune_motion.py``) and ``pfmap evaluate --params`` read and write them.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pfmap_jax.errors import DataError
from pfmap_jax.params import MapParams, default_params


class MotionParams(NamedTuple):
    """Every continuous parameter of ``pfmap_plus`` (array leaves; shapes ``[]`` but ``map``)."""

    decel: jax.Array  # []  linear deceleration per step
    kappa: jax.Array  # []  exponent of the straightness speed factor r^kappa
    social_w: jax.Array  # []  weight of the co-moving neighbours' velocities (group term)
    social_sx: jax.Array  # []  metres, spatial spread of the group kernel
    social_sv: jax.Array  # []  relative velocity spread of the group kernel
    w_goal: jax.Array  # []  weight of the goal bowl
    sigma_goal: jax.Array  # []  metres, spread of the goal bowl (only w_goal / sigma^2 matters)
    map: MapParams  # eq. 13's weights


def motion_map_params(dtype=jnp.float32) -> MapParams:
    """The map weights of ``pfmap_plus``: the paper's phi_in (3, 0.1), phi_l 20, phi_v 10; the
    candidates (phi_c) and phi_dmin at 0 (both hurt on validation, results/motion.md)."""
    p = default_params(dtype)
    return p._replace(cand_w=p.cand_w * 0.0, eta=jnp.asarray(0.0, dtype))


def motion_params(decel=0.01, kappa=1.0, social_w=1.0, social_sx=1.5, social_sv=0.3, w_goal=16.0, sigma_goal=1.0,
                  map_params: MapParams | None = None, dtype=jnp.float32) -> MotionParams:
    """A ``MotionParams`` from numbers (defaults: the research's pooled values; the shipped ones
    are the tables of ``methods.plus``)."""
    f = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    return MotionParams(f(decel), f(kappa), f(social_w), f(social_sx), f(social_sv), f(w_goal), f(sigma_goal),
                        motion_map_params(dtype) if map_params is None else map_params)


POSITIVE = ("social_sx", "social_sv", "sigma_goal")  # spreads: > 0; every other scalar >= 0


def params_to_json(params: MotionParams, path) -> None:
    """Write ``params`` as JSON: the scalars by name, the map weights under ``map``."""
    d = {k: float(v) for k, v in params._asdict().items() if k != "map"}
    d["map"] = {k: np.asarray(v).tolist() for k, v in params.map._asdict().items()}
    Path(path).write_text(json.dumps(d, indent=1))


def params_from_json(path) -> MotionParams:
    """Load what ``params_to_json`` (or ``experiments/tune_motion.py``) wrote; one-line
    ``DataError`` when the file is missing, malformed, non-finite or out of range."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such parameter file")
    ref = motion_params()
    try:
        raw = json.loads(path.read_text())
        out = {}
        for name in MotionParams._fields[:-1]:
            x = float(raw[name])
            if not np.isfinite(x) or x < 0 or (name in POSITIVE and x == 0):
                raise ValueError(f"{name} = {x} out of range")
            out[name] = jnp.asarray(x, jnp.float32)
        leaves = {}
        for name, default in ref.map._asdict().items():
            val = jnp.asarray(raw["map"][name], default.dtype)
            if val.shape != default.shape or not bool(jnp.all(jnp.isfinite(val))):
                raise ValueError(f"map.{name} has shape {val.shape} or is not finite")
            leaves[name] = val
    except (ValueError, KeyError, TypeError, json.JSONDecodeError) as err:
        raise DataError(f"{path}: bad motion parameter file ({err})") from None
    return MotionParams(**out, map=MapParams(**leaves))
