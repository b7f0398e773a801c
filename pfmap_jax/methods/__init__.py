"""Stage: the named prediction methods, as an explicit table name -> (factory, description).

  ``base``       ``Context`` (what a method may read), ``Predictor`` and ``Forecast``
  ``baselines``  ``cvm`` and ``linear``
  ``sim``        ``sim1`` and ``simk`` (matching only)
  ``pfmap``      ``pfmap`` (the paper's model)
  ``plus``       ``pfmap_plus`` (the map decides where and when, issue 11) and ``kinematic``
                 (its speed model alone), with their leave-one-scene-out parameter tables

``make(name, ctx)`` builds one; ``available()`` lists them. Nothing registers itself on
import: a new method is a row of ``METHODS``.
"""
from __future__ import annotations

from typing import Callable

from pfmap_jax.errors import DataError
from pfmap_jax.methods import baselines, pfmap, plus, sim
from pfmap_jax.methods.base import Context, Forecast, Predictor, local_predictor

METHODS: dict[str, tuple[Callable[[Context], Predictor], str]] = {
    "cvm": (baselines.make_cvm, "constant velocity: the last observed displacement repeated"),
    "linear": (baselines.make_linear, "least-squares line through the observed points, extrapolated"),
    "sim1": (sim.make_sim1, "Sim-1: the future of the most similar database structure"),
    "simk": (sim.make_simk, "Sim-k: weighted mean of the top-k matched futures (k=3, weights 1/(Res+eps))"),
    "pfmap": (pfmap.make_pfmap,
              "the paper's full model: matched candidates, destination, personality map, shortest path"),
    "pfmap_plus": (plus.make_pfmap_plus, "the map decides where and when: goal bowl, obstacles and "
                                         "personality terms, group co-motion, speed profile from the track"),
    "kinematic": (plus.make_kinematic, "pfmap_plus's speed model alone (decelerating, straightness-scaled "
                                       "speed), walked straight; no map"),
}


def available() -> dict[str, str]:
    """Method name -> one-line description."""
    return {name: desc for name, (_, desc) in METHODS.items()}


def make(name: str, ctx: Context) -> Predictor:
    """The predictor of method ``name`` for ``ctx`` (one-line ``DataError`` if unknown)."""
    if name not in METHODS:
        raise DataError(f"unknown method {name!r}; choose from {', '.join(sorted(METHODS))}")
    return METHODS[name][0](ctx)


__all__ = ["Context", "Forecast", "METHODS", "Predictor", "available", "local_predictor", "make"]
