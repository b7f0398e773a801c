"""The predictor interface: what a method is built from (``Context``) and what it returns.

A *method* is a factory ``make(ctx) -> Predictor``; the context says which database the
method may use (the training split of the scene under test, or all the bundled training
data for ``pfmap predict``) and never holds a test future. A ``Predictor`` is a function
of a ``Batch``: ``predictor(batch)`` is the world-frame prediction ``[B, p, 2]`` (NumPy),
``predictor.predict(batch)`` the same with the method's ``Diagnostics`` (``Forecast``).
"""
from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple

import numpy as np

from pfmap_jax.data.windows import WindowConfig
from pfmap_jax.model import Diagnostics
from pfmap_jax.types import Batch, to_world


@dataclasses.dataclass(frozen=True)
class Context:
    """What a method may read when it is built.

    ``scene``: the leave-one-out test scene (its training split is the database), or None
    for all bundled training data. ``params``: optional path of tuned weights (JSON).
    ``options``: (key, value) pairs of method settings, declared in ``methods.options``.
    ``exclude``: bundled sequence stems (``biwi_hotel``...) whose files leave the database,
    the self-matching guard of ``pfmap predict`` (``data.overlap``).
    """

    window: WindowConfig
    scene: str | None = None
    params: str | None = None
    options: tuple = ()  # (key, value) pairs for method-specific settings
    exclude: tuple = ()  # sequence stems left out of the database


class Forecast(NamedTuple):
    """A method's output for one batch."""

    world: np.ndarray  # [B, p, 2] world coordinates (float64)
    diagnostics: Diagnostics | None  # None for methods that report none


# agent-frame predictions [B, p, 2] and their diagnostics (or None) of a Batch
LocalFn = Callable[[Batch], tuple]


class Predictor:
    """A method bound to its context. Built from ``local(batch) -> (agent-frame predictions
    [B, p, 2], Diagnostics | None)``; brings the predictions back to the world frame.

    ``context``: whether the method reads anything of a sample but its own observed track
    (neighbours, history, obstacles); when False, a batch built with
    ``windows.iter_windows(..., context=False)`` gives the same predictions, faster."""

    __slots__ = ("_local", "context")

    def __init__(self, local: LocalFn, *, context: bool = True):
        self._local = local
        self.context = context

    def predict(self, batch: Batch) -> Forecast:
        """World-frame predictions [B, p, 2] of ``batch`` and their diagnostics."""
        if batch.size == 0:
            return Forecast(np.zeros((0, batch.fut.shape[1], 2)), None)
        local, diagnostics = self._local(batch)
        local = np.asarray(local, dtype=np.float64)
        return Forecast(to_world(local, batch.origin, batch.rotation), diagnostics)

    def __call__(self, batch: Batch) -> np.ndarray:
        """World-frame predictions [B, p, 2] (``predict(batch).world``)."""
        return self.predict(batch).world


def local_predictor(fn: Callable[[Batch], np.ndarray], *, context: bool = True) -> Predictor:
    """A ``Predictor`` from ``fn(batch) -> agent-frame predictions [B, p, 2]`` (no diagnostics)."""
    return Predictor(lambda batch: (fn(batch), None), context=context)
