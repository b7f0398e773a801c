"""What both models return and read: ``Prediction``, ``Diagnostics``, the constant-velocity
fallback and the parameter files.

A model's jitted chunk returns a ``Prediction`` (agent frame, leading axis B); its host side
turns it into a ``LocalForecast``: trajectories with a constant-velocity fallback wherever they are
not finite (never a NaN) and the ``Diagnostics`` counted over the batch. A field that a model
does not compute is None (an empty pytree node under ``jax.jit``, a field left out of
``Diagnostics.asdict``).
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pfmap_jax.errors import DataError


class Prediction(NamedTuple):
    """Per-query outputs of a chunk of B queries (agent frame). ``pfmap``: the first five;
    ``pfmap_plus``: all of them."""

    traj: jax.Array  # [B, p, 2]
    dest: jax.Array  # [B, 2] the destination (pfmap: eq. 14; pfmap_plus: the goal centre D)
    reached: jax.Array  # [B] bool  pfmap: the path reached the destination cell;
    # pfmap_plus: it ends in or next to D's cell, D inside the grid
    target_inside: jax.Array  # [B] bool  the destination lies inside the grid (pfmap_plus: the scaled one)
    iterations: jax.Array  # [B] int  relaxation sweeps to convergence
    scale: jax.Array | None = None  # [B] metres-per-cell factor of the grid (>= 1)
    started: jax.Array | None = None  # [B] bool  a finite path from an enterable start cell
    inside_unscaled: jax.Array | None = None  # [B] bool  the destination inside the grid at scale 1
    truncated: jax.Array | None = None  # [B] bool  the descent was cut at its cell limit


@dataclasses.dataclass(frozen=True)
class Diagnostics:
    """Counts over one batch of predictions (host-side Python numbers); a count that a model does
    not make is None and is left out of ``asdict``. The order of the fields is the order in
    which ``pfmap predict`` says them and ``results/table2_diagnostics.json`` stores them."""

    n: int  # queries
    blocked_start: int | None = None  # no finite path from the start cell: the speed model's straight walk
    goal_unreached: int | None = None  # the path ends more than a cell from D's cell, or D is off the grid
    scaled: int | None = None  # grids with metres per cell scaled up
    dest_outside_unscaled: int | None = None  # D outside the grid at scale 1
    unreached: int | None = None  # paths that did not reach their destination (straight-line fallback)
    dest_outside_grid: int | None = None  # destinations outside the grid they were solved on
    truncated: int | None = None  # descents cut at their cell limit
    nonfinite_fallback: int = 0  # non-finite trajectories replaced by constant velocity
    mean_scored: float | None = None  # database structures whose Res was computed, per query
    max_iterations: int = 0  # most relaxation sweeps of any query

    def asdict(self) -> dict:
        """The counts this model makes, by name, in field order."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if getattr(self, f.name) is not None}


class LocalForecast(NamedTuple):
    """A model's agent-frame trajectories of a batch and their diagnostics."""

    traj: np.ndarray  # [B, p, 2] agent frame (constant velocity where non-finite)
    diagnostics: Diagnostics


def cvm_fallback(obs, traj):
    """Never hand a NaN to a user: constant velocity wherever a trajectory is non-finite.

    obs [B, f, 2], traj [B, p, 2] (host) -> (traj [B, p, 2], bad [B] bool)."""
    bad = ~np.isfinite(traj).all(axis=(1, 2))
    if bad.any():
        p = traj.shape[1]
        vel = obs[bad, -1] - obs[bad, -2]
        traj = np.array(traj)
        traj[bad] = obs[bad, -1:] + vel[:, None] * np.arange(1, p + 1)[None, :, None]
    return traj, bad


def _to_json(tree):
    if isinstance(tree, tuple) and hasattr(tree, "_asdict"):
        return {k: _to_json(v) for k, v in tree._asdict().items()}
    return np.asarray(tree).tolist()


def _from_json(raw, like, check, prefix=""):
    if isinstance(like, tuple) and hasattr(like, "_asdict"):
        return type(like)(**{k: _from_json(raw[k], v, check, prefix + k + ".") for k, v in like._asdict().items()})
    name = prefix[:-1]
    val = jnp.asarray(raw, like.dtype)
    if val.shape != like.shape:
        raise ValueError(f"{name} has shape {val.shape}, expected {like.shape}")
    if not bool(jnp.all(jnp.isfinite(val))):
        raise ValueError(f"{name} is not finite")
    check(name, val)
    return val


def params_to_json(params, path) -> None:
    """Write a parameter pytree (a NamedTuple of arrays, nested) as JSON: leaves by field name,
    a nested tuple as an object of its own."""
    Path(path).write_text(json.dumps(_to_json(params), indent=1))


def params_from_json(path, like, check=lambda name, value: None, what: str = "parameter file"):
    """Read what ``params_to_json`` wrote, shaped and typed like ``like`` (a file of ``pfmap
    tune`` may hold it under ``"params"``). ``check(name, value)`` raises ``ValueError`` for a
    value out of range. A missing, malformed, mis-shaped, non-finite or out-of-range file is a
    one-line ``DataError`` that says ``what`` it is."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such parameter file")
    try:
        raw = json.loads(path.read_text())
        if isinstance(raw, dict) and "params" in raw:
            raw = raw["params"]
        return _from_json(raw, like, check)
    except (ValueError, KeyError, TypeError) as err:
        raise DataError(f"{path}: bad {what} ({err})") from None
