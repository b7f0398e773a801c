"""Stage: the named prediction methods, as an explicit table name -> (factory, description).

base (``Context``, ``Predictor``, ``Forecast``), baselines (cvm, linear), sim (sim1, simk),
pfmap, plus (pfmap_plus, kinematic and their tables), options (every ``--set`` key).
``make(name, ctx)`` builds one; a new method is a row of ``METHODS``."""
from __future__ import annotations

from typing import Callable, NamedTuple

from pfmap_jax.errors import DataError
from pfmap_jax.methods import baselines, options, pfmap, plus, sim
from pfmap_jax.methods.base import Context, Forecast, Predictor, local_predictor


class Method(NamedTuple):
    """A row of ``METHODS``."""

    factory: Callable[[Context], Predictor]
    description: str
    database: bool  # its prediction matches against the crowd database (so ``Context.exclude`` matters
    # to ``pfmap predict``'s guard); pfmap_plus's *sampler* (``methods.mixture``, ``evaluate --samples``)
    # matches too, on the scene's training database, and honours ``Context.exclude`` as well


METHODS: dict[str, Method] = {
    "cvm": Method(baselines.make_cvm, "constant velocity: the last observed displacement repeated", False),
    "linear": Method(baselines.make_linear, "least-squares line through the observed points, extrapolated", False),
    "sim1": Method(sim.make_sim1, "Sim-1: the future of the most similar database structure", True),
    "simk": Method(sim.make_simk, "Sim-k: weighted mean of the top-k matched futures (k=3, weights 1/(Res+eps))",
                   True),
    "pfmap": Method(pfmap.make_pfmap,
                    "the paper's full model: matched candidates, destination, personality map, shortest path", True),
    "pfmap_plus": Method(plus.make_pfmap_plus, "the map decides where and when: goal bowl, obstacles and "
                                               "personality terms, group co-motion, speed profile from the track",
                         False),
    "kinematic": Method(plus.make_kinematic, "pfmap_plus's speed model alone (decelerating, straightness-scaled "
                                             "speed), walked straight; no map", False),
}


def available() -> dict[str, str]:
    """Method name -> one-line description."""
    return {name: row.description for name, row in METHODS.items()}


def check_name(name: str) -> None:
    """A one-line ``DataError`` unless ``name`` is a method."""
    if name not in METHODS:
        raise DataError(f"unknown method {name!r}; choose from {', '.join(sorted(METHODS))}")


def uses_database(name: str) -> bool:
    """Whether method ``name`` matches against the crowd database."""
    check_name(name)
    return METHODS[name].database


def make(name: str, ctx: Context) -> Predictor:
    """The predictor of method ``name`` for ``ctx``: a one-line ``DataError`` if the name is
    unknown; each factory checks ``ctx.options`` once (``options.resolve``), before it builds
    anything."""
    check_name(name)
    return METHODS[name].factory(ctx)


__all__ = ["Context", "Forecast", "METHODS", "Method", "Predictor", "available", "check_name", "local_predictor",
           "make", "uses_database"]
