"""Per-kernel (XLA:CPU thunk) times of one jitted call, from a jax.profiler trace.

A host-side helper used by hand while writing the batch kernels (``maps/feature_map.py``,
``path/walk.py``, ``path/shortcut.py``), to see which XLA kernel of a stage costs what, e.g.
``kernel_times(jax.jit(f).lower(*args).compile(), args)``. Not run by any script.

``kernel_times(compiled, args, reps)`` -> list of
(us per call, count per call, name), heaviest first. On a shared machine a kernel may be
descheduled in any one call, so each kernel's figure is its total in the call where that
total was smallest (best of ``reps``), not the mean.
"""
from __future__ import annotations

import collections
import glob
import gzip
import json
import os
import tempfile

import jax


def kernel_times(compiled, args, reps: int = 3, top: int = 25):
    jax.block_until_ready(compiled(*args))
    d = tempfile.mkdtemp()
    with jax.profiler.trace(d, create_perfetto_trace=True):
        for _ in range(reps):
            jax.block_until_ready(compiled(*args))
    path = glob.glob(os.path.join(d, "**", "*.trace.json.gz"), recursive=True)[0]
    with gzip.open(path) as fh:
        tr = json.load(fh)
    ev = sorted((e for e in tr["traceEvents"] if e.get("ph") == "X"), key=lambda e: e["ts"])
    # split the events into the reps calls by the top-level executions
    tops = [e for e in ev if e["name"] == "ThunkExecutor::Execute (wait for completion)"]
    if len(tops) < reps:
        tops = [e for e in ev if e["name"].startswith("PjitFunction")][-reps:]
    bounds = [(t["ts"], t["ts"] + t["dur"]) for t in tops[-reps:]]
    best = {}
    cnt = {}
    for lo, hi in bounds:
        tot = collections.Counter()
        c = collections.Counter()
        for e in ev:
            if lo <= e["ts"] <= hi:
                tot[e["name"]] += e["dur"]
                c[e["name"]] += 1
        for n, t in tot.items():
            if t < best.get(n, float("inf")):
                best[n], cnt[n] = t, c[n]
    rows = sorted(((t, cnt[n], n) for n, t in best.items()), reverse=True)
    return rows[:top]
