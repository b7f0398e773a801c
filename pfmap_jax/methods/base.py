"""The predictor interface: what a method is built from (``Context``) and what it returns.

A method is a factory ``make(ctx) -> Predictor``; the context names the database it may use
and never holds a test future. ``predictor(batch)`` is the world-frame prediction [B, p, 2];
``predictor.predict(batch)`` adds the ``Diagnostics`` (``Forecast``).

Sampling: ``predict(batch, samples=k, seed=s)`` also returns ``Forecast.samples [B, k, p, 2]``
(world): sample 0 is the prediction, 1..k-1 the sampler's first draws (TrajNet++'s rule), so
best-of-k never loses to the prediction. A sampler is a ``SampleFn``::

    sampler(batch, k, keys) -> (agent-frame prediction [B, p, 2], Diagnostics | None,
                                agent-frame samples [B, k, p, 2])

``keys`` [B] from ``row_keys(batch, seed)`` depend only on the seed and the row's (scene,
start frame, agent), so a row draws the same samples in any batch. A sampler never reads
``batch.fut`` or ``batch.nbr_fut`` (tests/methods/test_leakage.py). Methods without one are
deterministic (samples asked: a one-line ``DataError``; ``evaluate`` scores them with k = 1)."""
from __future__ import annotations

import dataclasses
import zlib
from typing import Callable, NamedTuple

import jax
import numpy as np

from pfmap_jax.data.windows import WindowConfig
from pfmap_jax.errors import DataError
from pfmap_jax.models.common import Diagnostics
from pfmap_jax.types import Batch, to_world


@dataclasses.dataclass(frozen=True)
class Context:
    """What a method may read when it is built.

    scene: the leave-one-out test scene (its training split is the database), None for all
    bundled training data; params: a tuned-weights JSON path; options: (key, value) pairs
    (``methods.options``); exclude: sequence stems left out of the database (``data.overlap``);
    memory: the site's ``maps.memory.MemoryLayers`` or None (read by ``pfmap_plus`` only)."""

    window: WindowConfig
    scene: str | None = None
    params: str | None = None
    options: tuple = ()  # (key, value) pairs for method-specific settings
    exclude: tuple = ()  # sequence stems left out of the database
    memory: object = None  # maps.memory.MemoryLayers of the site, or None


class Forecast(NamedTuple):
    """A method's output for one batch."""

    world: np.ndarray  # [B, p, 2] world coordinates (float64)
    diagnostics: Diagnostics | None  # None for methods that report none
    samples: np.ndarray | None = None  # [B, k, p, 2] world coordinates, when samples were asked for


# agent-frame predictions [B, p, 2] and their diagnostics (or None) of a Batch
LocalFn = Callable[[Batch], tuple]
# (batch, k, keys [B]) -> (agent-frame predictions [B, p, 2], diagnostics, agent-frame samples [B, k, p, 2])
SampleFn = Callable[[Batch, int, jax.Array], tuple]


def check_count(value, what: str, *, least: int = 1) -> int:
    """A count given on the command line or in code: an int, or a string of one, >= ``least``
    (anything else, ``2.5``, ``2.0``, ``abc``, ``True``, is a one-line DataError)."""
    n = None
    if isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)):
        n = int(value)
    elif isinstance(value, str):
        try:
            n = int(value.strip())
        except ValueError:
            pass
    if n is None or n < least:
        raise DataError(f"{what} must be an integer >= {least}, got {value!r}")
    return n


def row_ids(batch: Batch) -> np.ndarray:
    """A 32-bit id of every row from (scene, start frame, agent id): [B] uint32 (CRC-32)."""
    return np.fromiter(
        (zlib.crc32(f"{s}|{int(fr)}|{float(a)!r}".encode()) for s, fr, a in
         zip(batch.scene, batch.start_frame, batch.agent_id)),
        dtype=np.uint32, count=batch.size)


def row_keys(batch: Batch, seed: int) -> jax.Array:
    """One typed PRNG key per row [B]: ``fold_in(key(seed), row_ids(batch))``."""
    seed = check_count(seed, "seed", least=0)
    base = jax.random.key(seed)
    return jax.vmap(jax.random.fold_in, in_axes=(None, 0))(base, jax.numpy.asarray(row_ids(batch)))


class Predictor:
    """A method bound to its context, from ``local(batch) -> (agent-frame predictions [B, p, 2],
    Diagnostics | None)`` and an optional ``SampleFn``; answers in the world frame. ``context``:
    whether it reads more than the own track (False: ``iter_windows(context=False)`` suffices)."""

    __slots__ = ("_local", "_sampler", "sampler_note", "context")

    def __init__(self, local: LocalFn, sampler: SampleFn | None = None, sampler_note: str = "", *,
                 context: bool = True):
        self._local = local
        self._sampler = sampler
        self.sampler_note = sampler_note or ("deterministic: one trajectory per agent" if sampler is None else "")
        self.context = context

    @property
    def can_sample(self) -> bool:
        """Whether ``predict(batch, samples=k)`` draws k futures (False: deterministic)."""
        return self._sampler is not None

    def predict(self, batch: Batch, samples: int = 0, seed: int = 0) -> Forecast:
        """World-frame predictions [B, p, 2] of ``batch``, their diagnostics and, when
        ``samples = k >= 1``, k futures per agent [B, k, p, 2]: the prediction, then k - 1
        draws from ``seed``."""
        if samples:
            k = check_count(samples, "samples")
            if self._sampler is None:
                raise DataError(f"this method is deterministic ({self.sampler_note}); it draws no samples")
        p = batch.fut.shape[1]
        if batch.size == 0:
            return Forecast(np.zeros((0, p, 2)), None, np.zeros((0, k, p, 2)) if samples else None)
        if not samples:
            local, diagnostics = self._local(batch)
            local = np.asarray(local, dtype=np.float64)
            return Forecast(to_world(local, batch.origin, batch.rotation), diagnostics)
        local, diagnostics, drawn = self._sampler(batch, k, row_keys(batch, seed))
        local = np.asarray(local, dtype=np.float64)
        world = to_world(local, batch.origin, batch.rotation)
        drawn = np.asarray(drawn, dtype=np.float64)  # [B, k, p, 2]
        if drawn.shape != (batch.size, k, p, 2):
            raise DataError(f"sampler returned {drawn.shape}, expected {(batch.size, k, p, 2)}")
        # sample 0 is the prediction itself, then the sampler's first k - 1 draws
        drawn = np.concatenate([local[:, None], drawn[:, : k - 1]], axis=1)
        drawn = to_world(drawn.reshape(batch.size, k * p, 2), batch.origin, batch.rotation).reshape(drawn.shape)
        return Forecast(world, diagnostics, drawn)

    def sample(self, batch: Batch, k: int, seed: int = 0) -> np.ndarray:
        """k sampled futures per agent, world frame [B, k, p, 2] (``predict(...).samples``)."""
        return self.predict(batch, samples=k, seed=seed).samples

    def __call__(self, batch: Batch) -> np.ndarray:
        """World-frame predictions [B, p, 2] (``predict(batch).world``)."""
        return self.predict(batch).world


def local_predictor(fn: Callable[[Batch], np.ndarray], sampler: SampleFn | None = None,
                    sampler_note: str = "", *, context: bool = True) -> Predictor:
    """A ``Predictor`` from ``fn(batch) -> agent-frame predictions [B, p, 2]`` (no diagnostics)."""
    return Predictor(lambda batch: (fn(batch), None), sampler, sampler_note, context=context)
