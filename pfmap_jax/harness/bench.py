"""Benchmark harness (``pfmap bench``): per-stage throughput of the full model and the
shortest-path references; the report is ``bench_report``. Host-side.

Stages, per batch size B (one scene's test queries, tiled): ``matching`` (``PFMap.candidates``),
``map`` (personality, destination and map in one jitted call), ``relaxation`` (Bellman-Ford
to convergence, one call), ``relaxation_threads`` (``relax_batch`` from threads, checked
bit-equal), ``path`` (descent + walk) and ``predictor`` (``PFMap.predict_local``). Jitted stages
are compiled ahead of time (compile timed apart) and run ``repeats`` times; host loops report
the first call and the median of later ones.

References on the same cost maps: ``scipy`` (``csgraph.dijkstra`` per query, graph building
included), ``scipy_procs`` (that loop over as many processes as ``relax_batch`` has threads)
and ``numpy`` (``path/reference.py`` on ``numpy_sample`` queries, extrapolated); both must
agree with JAX to 1e-4 relative, else the harness raises. Peak memory is the process's max RSS
so far."""
from __future__ import annotations

import dataclasses
import functools
import multiprocessing as mp
import os
import platform
import resource
import time
from concurrent.futures import ProcessPoolExecutor

import jax
import jax.numpy as jnp
import numpy as np

from pfmap_jax import memo
from pfmap_jax.data.windows import WindowConfig, scene_batch
from pfmap_jax.grid import GridConfig
from pfmap_jax.harness.evaluate import evaluate
from pfmap_jax.maps.query import query_maps
from pfmap_jax.methods import Context
from pfmap_jax.methods.pfmap import model_from_context
from pfmap_jax.path import reference
from pfmap_jax.path.cost import cell_cost
from pfmap_jax.path.relax import relax_batch
from pfmap_jax.path.relax import distance_one, distance_to_target
from pfmap_jax.path.walk import batch_paths
from pfmap_jax.threads import default_workers
from pfmap_jax.types import Batch, query_arrays

REL_TOL = 1e-4


def peak_rss_mib() -> float:
    """Peak resident set size of this process so far (MiB; Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _block(tree):
    return jax.tree.map(lambda a: a.block_until_ready() if hasattr(a, "block_until_ready") else a, tree)


def time_jitted(fn, args, repeats: int = 3) -> dict:
    """AOT-compile ``fn(*args)`` (array arguments only) and time it: {"compile_s", "run_s" (best of
    ``repeats``), "median_s", "cpu_s" (best process CPU time), "out"}."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    runs, cpus = [], []
    out = None
    for _ in range(max(1, repeats)):
        t0, c0 = time.perf_counter(), time.process_time()
        out = _block(compiled(*args))
        runs.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return {"compile_s": compile_s, "run_s": float(np.min(runs)), "median_s": float(np.median(runs)),
            "cpu_s": float(np.min(cpus)), "out": out}


def time_host(fn, repeats: int = 2) -> dict:
    """First call (includes any compilation) and the best of ``repeats`` later calls. Every call
    starts with the per-batch caches emptied (``memo.clear_all``), so none reads an earlier
    call's descriptors or matches."""
    memo.clear_all()
    t0 = time.perf_counter()
    out = _block(fn())
    first = time.perf_counter() - t0
    runs, cpus = [], []
    for _ in range(max(1, repeats)):
        memo.clear_all()
        t0, c0 = time.perf_counter(), time.process_time()
        out = _block(fn())
        runs.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    run_s = float(np.min(runs))
    return {"first_s": first, "compile_s": max(first - run_s, 0.0), "run_s": run_s,
            "median_s": float(np.median(runs)), "cpu_s": float(np.min(cpus)), "out": out}


def tile_batch(batch: Batch, n: int) -> Batch:
    """The first ``n`` queries of ``batch``, repeating it when it holds fewer (host-side)."""
    idx = np.arange(n) % batch.size
    return batch.take(idx)


def _assert_same(ref, got, what: str):
    ref = np.asarray(ref, np.float64)
    got = np.asarray(got, np.float64)
    fin = np.isfinite(ref)
    if not np.array_equal(fin, np.isfinite(got)):
        raise AssertionError(f"{what}: reachable cells differ ({int((fin != np.isfinite(got)).sum())} cells)")
    err = np.abs(ref[fin] - got[fin]) / np.maximum(np.abs(ref[fin]), 1e-12)
    if err.size and err.max() > REL_TOL:
        raise AssertionError(f"{what}: distances differ by {err.max():.2e} relative (tolerance {REL_TOL})")
    return float(err.max()) if err.size else 0.0


@functools.partial(jax.jit, static_argnames=("temperature", "floor"))
def _costs(weights, passable, scale, *, temperature, floor):
    return jax.vmap(lambda w, ok: cell_cost(w, ok, scale, temperature=temperature, floor=floor))(weights, passable)


def _relax(cost, target_ij, *, cell: float):
    return jax.vmap(lambda c, t: distance_to_target(c, t, cell=cell))(cost, target_ij)


def _paths(dist, cost, obs_last, dest, *, grid: GridConfig, p: int):
    return batch_paths(dist, cost, obs_last, dest, grid, p)


@dataclasses.dataclass
class BenchConfig:
    """What to run. ``batches``: batch sizes; ``scene``: whose test split and database."""

    batches: tuple = (256, 1024, 4096)
    scene: str = "univ"
    horizon: int = 12
    numpy_sample: int = 32  # queries the heapq reference runs per batch size
    scipy_sample: int | None = None  # None: every query of the batch
    workers: int | None = None  # threads of relax_batch, processes of the SciPy pool (None: every CPU)
    scipy_procs: bool = True  # also time the SciPy loop split over ``workers`` processes
    repeats: int = 5


def _per_query(seconds: float, n: int) -> float:
    return seconds / max(n, 1)


def bench_batch(model, batch: Batch, cfg: BenchConfig) -> dict:
    """All stages and both references for one batch (see the module docstring)."""
    B = batch.size
    mcfg, params = model.cfg.map, model.params
    grid = mcfg.grid
    row = {"batch": B}

    # matching
    m = time_host(lambda: model.candidates(batch), repeats=max(1, cfg.repeats - 1))
    cand, cand_mask, _ = m["out"]
    row["matching"] = _stage(m, B)

    # map construction (personality, destination, eq. 13)
    args = (params, query_arrays(batch), jnp.asarray(cand, jnp.float32), jnp.asarray(cand_mask))
    tm = time_jitted(lambda prm, q, c, m: query_maps(prm, mcfg, q, c, m), args, cfg.repeats)
    fm, dest, _person = tm["out"]
    row["map"] = _stage(tm, B)

    # relaxation, on explicit cost maps that the references reuse
    cost = _costs(fm.weights, fm.passable, params.cost_scale,
                  temperature=model.cfg.cost_temperature, floor=model.cfg.cost_floor).block_until_ready()
    target = fm.target_ij
    rx = time_jitted(functools.partial(_relax, cell=grid.cell), (cost, target), cfg.repeats)
    dist, iters = rx["out"]
    row["relaxation"] = _stage(rx, B)
    # the vmap rule of distance_to_target against the plain vmapped while_loop: bit for bit
    plain_d, plain_it = jax.jit(jax.vmap(lambda c, t: distance_one(c, t, grid.cell)))(cost, target)
    if not (np.array_equal(np.asarray(plain_d), np.asarray(dist)) and np.array_equal(np.asarray(plain_it), np.asarray(iters))):
        raise AssertionError("batched relaxation differs from the plain vmapped loop")
    row["relaxation"]["bitwise_equal_plain_loop"] = True
    row["relaxation"]["max_iterations"] = int(np.max(iters))
    row["relaxation"]["mean_iterations"] = float(np.mean(iters))
    # the host API on every CPU: the same jitted relaxation on chunks from concurrent threads
    workers = cfg.workers or default_workers()
    cost_np, target_np, dist_np = np.asarray(cost), np.asarray(target), np.asarray(dist)
    rt = time_host(lambda: relax_batch(cost_np, target_np, cell=grid.cell, workers=workers), cfg.repeats)
    if not (np.array_equal(rt["out"][0], dist_np) and np.array_equal(rt["out"][1], np.asarray(iters))):
        raise AssertionError("threaded relaxation differs from the single call")
    row["relaxation_threads"] = {**_stage(rt, B), "workers": workers, "bitwise_equal_single_call": True}

    # path extraction + resampling
    obs_last = jnp.asarray(batch.obs[:, -1], jnp.float32)
    pt = time_jitted(functools.partial(_paths, grid=grid, p=mcfg.horizon), (dist, cost, obs_last, dest), cfg.repeats)
    row["path"] = _stage(pt, B)

    row.update(_references(cfg, cost_np, target_np, dist_np, grid.cell, rx, workers, row))

    # the whole predictor, as shipped (chunked)
    pr = time_host(lambda: model.predict_local(batch), repeats=max(1, cfg.repeats - 1))
    row["predictor"] = _stage(pr, B)
    row["queries_per_s"] = row["predictor"]["queries_per_s"]
    # the stages compose to the predictor (same maps, same paths)
    traj_stages = np.asarray(pt["out"][0])
    row["stages_match_predictor_max_abs"] = float(np.nanmax(np.abs(traj_stages - pr["out"])))
    row["peak_rss_mib"] = peak_rss_mib()
    return row


def _references(cfg, cost_np, target_np, dist_np, cell, rx, workers, row) -> dict:
    """The SciPy and NumPy references on the relaxation's cost maps, checked against its distances,
    and the speedups of the relaxation (``rx``) and of ``row``'s threaded one over them."""
    B = len(cost_np)
    out = {}
    n_sp = B if cfg.scipy_sample is None else min(B, cfg.scipy_sample)
    reference.scipy_distance(cost_np[0], target_np[0], cell)  # builds the cached edge pattern outside the timing
    sp = _time_loop(lambda b: reference.scipy_distance(cost_np[b], target_np[b], cell), n_sp, cfg.repeats)
    err_sp = max(_assert_same(sp["out"][b], dist_np[b], f"scipy query {b}") for b in range(n_sp))
    # the same SciPy loop split over as many processes as relax_batch has threads (like for like)
    if cfg.scipy_procs:
        spt = _time_procs(cost_np[:n_sp], target_np[:n_sp], cell, cfg.repeats, workers)
        err_spt = max(_assert_same(spt["out"][b], dist_np[b], f"scipy (processes) query {b}") for b in range(n_sp))
    n_np = min(B, cfg.numpy_sample)
    npy = _time_loop(lambda b: reference.dijkstra_to_target(cost_np[b], target_np[b], cell=cell),
                     n_np, 1)
    err_np = max(_assert_same(npy["out"][b], dist_np[b], f"numpy query {b}") for b in range(n_np))
    jax_pq = _per_query(rx["run_s"], B)
    out["scipy"] = {"queries": n_sp, "s_per_query": _per_query(sp["run_s"], n_sp),
                    "cpu_s_per_query": _per_query(sp["cpu_s"], n_sp), "max_rel_err": err_sp}
    out["numpy"] = {"queries": n_np, "s_per_query": _per_query(npy["run_s"], n_np),
                    "cpu_s_per_query": _per_query(npy["cpu_s"], n_np), "max_rel_err": err_np,
                    "extrapolated_s": _per_query(npy["run_s"], n_np) * B}
    if cfg.scipy_procs:
        out["scipy_procs"] = {"queries": n_sp, "workers": workers, "s_per_query": _per_query(spt["run_s"], n_sp),
                              "max_rel_err": err_spt}
    out["speedup_vs_scipy"] = out["scipy"]["s_per_query"] / jax_pq
    thr_pq = row["relaxation_threads"]["s_per_query"]
    out["speedup_threads_vs_scipy"] = out["scipy"]["s_per_query"] / thr_pq
    if cfg.scipy_procs:
        out["speedup_threads_vs_scipy_procs"] = out["scipy_procs"]["s_per_query"] / thr_pq
    out["speedup_threads_vs_numpy"] = out["numpy"]["s_per_query"] / thr_pq
    out["speedup_vs_numpy"] = out["numpy"]["s_per_query"] / jax_pq
    jax_cpu = _per_query(rx["cpu_s"], B)
    out["speedup_vs_scipy_cpu"] = out["scipy"]["cpu_s_per_query"] / jax_cpu
    out["speedup_vs_numpy_cpu"] = out["numpy"]["cpu_s_per_query"] / jax_cpu
    return out


def _time_loop(fn, n: int, repeats: int) -> dict:
    """A per-query Python loop over n queries, best of ``repeats`` (wall and process CPU)."""
    runs, cpus, out = [], [], None
    for _ in range(max(1, repeats)):
        t0, c0 = time.perf_counter(), time.process_time()
        out = [fn(b) for b in range(n)]
        runs.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return {"run_s": float(np.min(runs)), "cpu_s": float(np.min(cpus)), "out": out}


def _scipy_chunk(args):
    """Worker of ``_time_procs``: SciPy distances of a chunk of queries."""
    cost, target, cell = args
    return [reference.scipy_distance(c, t, cell) for c, t in zip(cost, target)]


def _time_procs(cost, target, cell: float, repeats: int, workers: int) -> dict:
    """The SciPy loop over ``workers`` processes (the loop holds the GIL), best of ``repeats``;
    start-up excluded, transfers included. cost [n, H, W], target [n, 2]."""
    n = len(cost)
    bounds = np.linspace(0, n, workers + 1).astype(int)
    chunks = [(cost[a:b], target[a:b], cell) for a, b in zip(bounds[:-1], bounds[1:])]
    runs, out = [], None
    with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
        list(pool.map(_scipy_chunk, [(cost[:1], target[:1], cell)] * workers))  # start-up and imports
        for _ in range(max(1, repeats)):
            t0 = time.perf_counter()
            out = [d for part in pool.map(_scipy_chunk, chunks) for d in part]
            runs.append(time.perf_counter() - t0)
    return {"run_s": float(np.min(runs)), "out": out}


def _stage(t: dict, B: int) -> dict:
    return {
        "compile_s": t["compile_s"],
        "run_s": t["run_s"],
        "median_s": t["median_s"],
        "cpu_s": t["cpu_s"],
        "s_per_query": _per_query(t["run_s"], B),
        "queries_per_s": B / t["run_s"] if t["run_s"] > 0 else float("inf"),
        **({"first_call_s": t["first_s"]} if "first_s" in t else {}),
    }


def run_bench(cfg: BenchConfig = BenchConfig(), progress=print) -> dict:
    """Every batch size of ``cfg``; returns the JSON-able result."""
    window = WindowConfig(pred_len=cfg.horizon)
    queries = scene_batch(cfg.scene, "test", window)
    model = model_from_context(Context(window=window, scene=cfg.scene))
    rows = []
    for B in cfg.batches:
        progress(f"bench: batch {B} ...")
        rows.append(bench_batch(model, tile_batch(queries, int(B)), cfg))
        r = rows[-1]
        progress(f"  relaxation {r['relaxation']['s_per_query'] * 1e6:.1f} us/query, "
                 f"scipy {r['scipy']['s_per_query'] * 1e6:.1f} us/query ({r['speedup_vs_scipy']:.1f}x), "
                 f"numpy x{r['speedup_vs_numpy']:.0f}; threads {r['relaxation_threads']['s_per_query'] * 1e6:.1f} "
                 f"us/query ({r['speedup_threads_vs_scipy']:.1f}x); predictor {r['queries_per_s']:.0f} q/s")
    return {
        "config": dataclasses.asdict(cfg),
        "database_size": int(model.db.descriptor.shape[0]),
        "scene_test_queries": int(queries.size),
        "grid": list(model.cfg.map.grid.shape),
        "chunk": model.cfg.chunk,
        "predictor_workers": model.workers or default_workers(),
        "machine": machine_info(),
        "memory_note": "peak_rss_mib: resource.getrusage(RUSAGE_SELF).ru_maxrss, process peak so far (monotone)",
        "batches": {str(r["batch"]): r for r in rows},
    }


def machine_info() -> dict:
    return {
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "jax": jax.__version__,
        "devices": [str(d) for d in jax.devices()],
    }


def time_evaluation(methods=("linear", "cvm", "kinematic", "sim1", "simk", "pfmap", "pfmap_plus"),
                    horizon: int = 12) -> dict:
    """The whole five-scene evaluation of every method, twice in this process: cold (compiles,
    builds the databases and indices) and warm (reuses them and the cached windows; every
    per-batch cache, ``memo.IdentityCache``, is emptied before each run)."""
    out = {"methods": list(methods), "horizon": horizon}
    for name in ("first_s", "second_s"):
        memo.clear_all()  # no run reads another's per-batch results (matches, scoring inputs)
        t0 = time.perf_counter()
        ev = evaluate(list(methods), horizons=[horizon], progress=False)
        out[name] = time.perf_counter() - t0
        out[name.replace("_s", "_per_method_s")] = _sum_by_method(ev.seconds)
    out["samples"] = int(sum(ev.samples.values()))
    out["peak_rss_mib"] = peak_rss_mib()
    avg = ev.table[ev.table.scene == "avg"]
    out["avg_ade"] = {r.method: float(r.ade) for r in avg.itertuples()}
    out["avg_fde"] = {r.method: float(r.fde) for r in avg.itertuples()}
    return out


def _sum_by_method(seconds: dict) -> dict:
    acc: dict = {}
    for (_scene, method, _h), s in seconds.items():
        acc[method] = acc.get(method, 0.0) + s
    return {k: round(v, 3) for k, v in acc.items()}
