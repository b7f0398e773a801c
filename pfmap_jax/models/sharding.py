"""Beyond one device: the query batch sharded over a device mesh, and streaming in chunks.

The per-query stages are independent across queries (``predict_chunk`` is a vmap), so the
batch axis is the one to shard: every device holds ``chunk / n_devices`` queries and a
replicated copy of the parameters, and no device ever talks to another. This module

* builds a one-axis ``jax.sharding.Mesh`` over the devices (``batch_mesh``);
* wraps ``models.pfmap.predict_chunk`` in ``jax.jit`` with ``in_shardings`` / ``out_shardings``
  (``NamedSharding(mesh, PartitionSpec("batch"))`` for queries and outputs, replicated
  ``PartitionSpec()`` for the parameters) around a ``jax.shard_map`` body, so each device
  runs the unchanged per-query kernels on its own rows (``sharded_predict_chunk``);
* streams a batch too large for memory through fixed-size chunks with a generator
  (``predict_stream``): matching (host) and the jitted stages see one chunk at a time, the
  next chunk is dispatched before the previous one is copied back (JAX dispatch is
  asynchronous), and results are yielded chunk by chunk.

Multi-host use (``jax.distributed.initialize``) is described in ``docs/multihost.md``;
with several processes ``jax.devices()`` lists every host's devices and the same code
shards over all of them. Host-side orchestration; the kernels are those of ``models.pfmap``.
"""
from __future__ import annotations

import functools
from typing import Iterable, Iterator

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from pfmap_jax.models.common import Prediction, cvm_fallback
from pfmap_jax.models.pfmap import ModelConfig, predict_chunk
from pfmap_jax.threads import pad_rows
from pfmap_jax.types import Batch, query_arrays

AXIS = "batch"


def batch_mesh(devices=None, axis: str = AXIS) -> Mesh:
    """A one-axis mesh over ``devices`` (default: every device of every process)."""
    devs = np.asarray(jax.devices() if devices is None else devices)
    return Mesh(devs.reshape(-1), (axis,))


def batch_sharding(mesh: Mesh) -> NamedSharding:
    """Leading (query) axis split over the mesh, the rest whole."""
    return NamedSharding(mesh, P(mesh.axis_names[0]))


def replicated(mesh: Mesh) -> NamedSharding:
    return NamedSharding(mesh, P())


@functools.lru_cache(maxsize=16)
def sharded_predict_chunk(cfg: ModelConfig, mesh: Mesh):
    """``predict_chunk`` for ``cfg`` with the batch sharded over ``mesh``.

    Returns ``f(params, q, cand, cand_mask) -> Prediction`` (jitted; leading dimension of
    every query array a multiple of the mesh size). Parameters are replicated; queries,
    candidates and every output field are split along the batch axis.
    """
    bs, rep = batch_sharding(mesh), replicated(mesh)
    axis = mesh.axis_names[0]

    def local(params, q, cand, cand_mask):  # one device's rows
        return predict_chunk(params, cfg, q, cand, cand_mask)

    body = jax.shard_map(
        local, mesh=mesh, in_specs=(P(), P(axis), P(axis), P(axis)), out_specs=P(axis),
        check_vma=False,  # the kernels' while_loops carry constants that are not per-device typed
    )
    return jax.jit(body, in_shardings=(rep, bs, bs, bs), out_shardings=bs)


def _chunks(source, chunk: int) -> Iterator[Batch]:
    """Slices of one big ``Batch``, or the batches of an iterable re-cut to ``chunk`` rows."""
    if isinstance(source, Batch):
        for lo in range(0, source.size, chunk):
            yield source.take(np.arange(lo, min(source.size, lo + chunk)))
        return
    pending: list[Batch] = []
    held = 0
    for b in source:
        pending.append(b)
        held += b.size
        while held >= chunk:
            whole = _concat(pending)
            yield whole.take(np.arange(chunk))
            rest = whole.take(np.arange(chunk, whole.size))
            pending, held = ([rest] if rest.size else []), rest.size
    if held:
        yield _concat(pending)


def _concat(parts: list[Batch]) -> Batch:
    if len(parts) == 1:
        return parts[0]
    return Batch(*(np.concatenate([np.asarray(getattr(p, f)) for p in parts]) for f in Batch._fields))


def predict_stream(
    model,
    source: Batch | Iterable[Batch],
    *,
    chunk: int | None = None,
    mesh: Mesh | None = None,
) -> Iterator[tuple[Batch, np.ndarray, Prediction]]:
    """Predict a stream of queries chunk by chunk; yields ``(chunk_batch, traj, pred)``.

    model: a ``PFMap`` (its database, matcher, parameters and config). source: one
    ``Batch`` (sliced) or any iterable of ``Batch`` (e.g. read lazily from files; re-cut to
    ``chunk`` rows). ``chunk`` defaults to ``model.cfg.chunk`` and is rounded up to a
    multiple of the mesh size; every chunk is padded to it, so there is one compilation.
    ``mesh=None``: the plain single-device ``predict_chunk``. ``traj`` [n, p, 2] is in the
    agent frame with ``PFMap.predict_local``'s constant-velocity fallback for non-finite
    paths; ``pred`` holds the raw per-query diagnostics (NumPy, n rows).
    Only one chunk's arrays are live on the devices (plus the one in flight).
    """
    n_dev = 1 if mesh is None else int(mesh.devices.size)
    size = int(chunk or model.cfg.chunk)
    size = -(-size // n_dev) * n_dev
    fn = None if mesh is None else sharded_predict_chunk(model.cfg, mesh)

    def dispatch(b: Batch):
        cand, cand_mask, _ = model.candidates(b)
        q = jax.tree.map(np.asarray, query_arrays(b))
        args = pad_rows((q, np.asarray(cand, np.float32), np.asarray(cand_mask)), size)
        if fn is None:
            return predict_chunk(model.params, model.cfg, *jax.tree.map(jnp.asarray, args))
        return fn(model.params, *args)

    def collect(b: Batch, out) -> tuple[Batch, np.ndarray, Prediction]:
        pred = jax.tree.map(lambda a: np.asarray(a)[: b.size], out)
        traj, _ = cvm_fallback(b.obs, np.array(pred.traj))
        return b, traj, pred

    in_flight = None
    for b in _chunks(source, size):
        if b.size == 0:
            continue
        out = dispatch(b)  # asynchronous: runs while the previous chunk is copied back
        if in_flight is not None:
            yield collect(*in_flight)
        in_flight = (b, out)
    if in_flight is not None:
        yield collect(*in_flight)


def predict_sharded(model, batch: Batch, *, mesh: Mesh | None = None, chunk: int | None = None) -> np.ndarray:
    """All of ``batch`` through ``predict_stream`` on ``mesh`` (default: all devices).

    Returns agent-frame trajectories [B, p, 2], equal to ``model.predict_local(batch)``.
    """
    mesh = batch_mesh() if mesh is None else mesh
    parts = [traj for _, traj, _ in predict_stream(model, batch, chunk=chunk, mesh=mesh)]
    if not parts:
        return np.zeros((0, model.cfg.map.horizon, 2))
    return np.concatenate(parts)


__all__ = [
    "AXIS", "batch_mesh", "batch_sharding", "predict_sharded", "predict_stream",
    "replicated", "sharded_predict_chunk",
]
