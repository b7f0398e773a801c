"""Per-kernel (XLA:CPU thunk) times of one jitted call, from a jax.profiler trace.

Usage (host-side helper): ``kernel_times(compiled, args, reps)`` -> list of
(total us over reps / reps, count, name), heaviest first.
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
    ev = [e for e in tr["traceEvents"] if e.get("ph") == "X"]
    tot = collections.Counter()
    cnt = collections.Counter()
    for e in ev:
        tot[e["name"]] += e["dur"]
        cnt[e["name"]] += 1
    rows = sorted(((t / reps, cnt[n] // reps, n) for n, t in tot.items()), reverse=True)
    return rows[:top]
