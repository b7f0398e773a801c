"""Side-by-side timing helpers for the proto benchmarks (host-side).

Every function is AOT-compiled first, then the functions are called in turn, ``reps``
rounds, so that old and new see the same machine load; each figure is the best round.
Wall time and process CPU time (all threads) are both kept: on a shared machine the CPU
time of a call is the steadier of the two.
"""
from __future__ import annotations

import time

import jax


def compile_all(fns: dict, args: tuple) -> dict:
    return {k: jax.jit(f).lower(*args).compile() for k, f in fns.items()}


def side_by_side(fns: dict, args: tuple, reps: int = 9, n: int = 1, compiled: dict | None = None):
    """{name: (best wall s, best cpu s, output)} for each function of ``fns`` on ``args``."""
    cs = compiled or compile_all(fns, args)
    wall = {k: float("inf") for k in cs}
    cpu = {k: float("inf") for k in cs}
    out = {}
    for k, c in cs.items():  # warm-up
        out[k] = jax.block_until_ready(c(*args))
    for _ in range(reps):
        for k, c in cs.items():
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(n):
                r = c(*args)
            jax.block_until_ready(r)
            wall[k] = min(wall[k], (time.perf_counter() - t0) / n)
            cpu[k] = min(cpu[k], (time.process_time() - c0) / n)
    return {k: (wall[k], cpu[k], out[k]) for k in cs}
