"""The predictor interface and the registry of named methods.

A *predictor* takes a ``Batch`` and returns world-frame predictions ``[B, p, 2]``
(NumPy). A *method* is a factory ``make(ctx) -> predictor``; the context says which
database the method may use (the training split of the scene under test, or all the
bundled training data for ``pfmap predict``) and never holds a test future.
"""
from __future__ import annotations

import dataclasses
from typing import Callable, Protocol

import numpy as np

from .types import Batch, to_world
from .windows import WindowConfig


class Predictor(Protocol):
    def __call__(self, batch: Batch) -> np.ndarray:  # [B, p, 2] world frame
        ...


@dataclasses.dataclass(frozen=True)
class Context:
    """What a method may read when it is built.

    ``scene``: the leave-one-out test scene (its training split is the database), or None
    for all bundled training data. ``params``: optional path of tuned weights (JSON).
    """

    window: WindowConfig
    scene: str | None = None
    params: str | None = None
    options: tuple = ()  # (key, value) pairs for method-specific settings


_REGISTRY: dict[str, Callable[[Context], Predictor]] = {}
_DESCRIPTIONS: dict[str, str] = {}


def register(name: str, description: str):
    def deco(make):
        _REGISTRY[name] = make
        _DESCRIPTIONS[name] = description
        return make

    return deco


def available() -> dict[str, str]:
    """Method name -> one-line description."""
    _load_builtin()
    return dict(_DESCRIPTIONS)


def make(name: str, ctx: Context) -> Predictor:
    _load_builtin()
    if name not in _REGISTRY:
        from .io import DataError

        raise DataError(f"unknown method {name!r}; choose from {', '.join(sorted(_REGISTRY))}")
    return _REGISTRY[name](ctx)


def local_predictor(fn) -> Predictor:
    """Wrap ``fn(batch) -> agent-frame predictions [B, p, 2]`` into a world-frame predictor."""

    def predict(batch: Batch) -> np.ndarray:
        if batch.size == 0:
            return np.zeros((0, batch.fut.shape[1], 2))
        local = np.asarray(fn(batch), dtype=np.float64)
        return to_world(local, batch.origin, batch.rotation)

    return predict


def _load_builtin():
    # Importing the modules registers their methods; kept lazy so the core never imports
    # methods it does not use.
    from . import methods_builtin  # noqa: F401
    from . import methods_sim  # noqa: F401
    from . import methods_pfmap  # noqa: F401
