"""Old vs new, side by side in one process: each map term, the map, the path stages and the
whole per-query jitted part (``predict_chunk``), in microseconds per query.

    PYTHONPATH=<worktree> python proto/bench_stages.py [--batch 4096] [--chunk 1024] [--reps 9]

Queries: the ``univ`` test split tiled to the batch (as ``bench.py`` does), candidates from
the shipped matcher, pfmap and pfmap_plus configurations. Every jitted function is
AOT-compiled first; then the old and new functions of a row are called in turn, ``reps``
rounds, and each figure is the best round (wall and process CPU time over all threads).
The machine is shared: compare within a row (the ratio), not across runs.
"""
from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import sys

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))

import data  # noqa: E402
import fast_map as FM  # noqa: E402
import fast_path as FP  # noqa: E402
from timing import side_by_side  # noqa: E402

from pfmap_jax import feature_map as F  # noqa: E402
from pfmap_jax.destination import predict_destination  # noqa: E402
from pfmap_jax.feature_map import _maps_from_arrays  # noqa: E402
from pfmap_jax.influence import neighbour_influence  # noqa: E402
from pfmap_jax.model import predict_chunk  # noqa: E402
from pfmap_jax.personality import personality  # noqa: E402
from pfmap_jax.shortest_path import cell_cost, distance_to_target, relax_batch  # noqa: E402
from pfmap_jax.threads import map_chunks  # noqa: E402

V = jax.vmap


def _row(rows, name, res, B, old="old", new="new"):
    (wo, co, _), (wn, cn, _) = res[old], res[new]
    r = {"stage": name, "old_us": wo / B * 1e6, "new_us": wn / B * 1e6, "ratio": wo / wn,
         "old_cpu_us": co / B * 1e6, "new_cpu_us": cn / B * 1e6}
    rows.append(r)
    print(f"{name:34s} {r['old_us']:9.2f} {r['new_us']:9.2f} {r['ratio']:7.1f}x   "
          f"(cpu {r['old_cpu_us']:8.2f} {r['new_cpu_us']:8.2f})", flush=True)
    return r


def term_rows(d, B, reps, rows):
    """Each map term alone, old kernel vs new kernel, on the same inputs."""
    params = jax.tree.map(jnp.asarray, d["params"])
    mcfg = d["cfg"].map
    g = mcfg.grid
    q = {k: jnp.asarray(v) for k, v in d["q"].items()}
    cand, cm = jnp.asarray(d["cand"]), jnp.asarray(d["cand_mask"])
    pers = jax.jit(V(lambda h, m, n: personality(h, m, n, f=8)))(q["hist"], q["hist_mask"], q["hist_nn"])
    dest = jax.jit(V(lambda o, c, m, n: predict_destination(params, mcfg, o, c, m, n)))(q["obs"], cand, cm, q["obs_steps"])
    start = q["obs"][:, -1]

    def pair(name, old, new, args):
        _row(rows, name, side_by_side({"old": old, "new": new}, args, reps=reps), B)

    pair("  personality (l, v, d)",
         V(lambda h, m, n: personality(h, m, n, f=8)),
         lambda h, m, n: FM.fast_personalities(mcfg, h, m, n, f=8),
         (q["hist"], q["hist_mask"], q["hist_nn"]))

    def nb_new(o, n, m):
        K, f = n.shape[1], n.shape[2]
        inf = V(lambda a, b, c: neighbour_influence(a, b, c, dt=mcfg.dt))(o, n, m)
        vals = jnp.where(m, -params.nbr_scale * (params.nbr_decay ** jnp.arange(f - 1, -1, -1.0))[None] * inf, 0.0)
        return FM.scatter_cells(g, n.reshape(-1, K * f, 2), vals.reshape(-1, K * f))

    pair("  phi_in (influence + scatter)", V(lambda o, n, m: F.neighbour_term(params, mcfg, o, n, m)), nb_new,
         (q["obs"], q["nbr"], q["nbr_mask"]))

    def cand_new(c, m):
        n = mcfg.n_candidates
        w = params.cand_w[:n][None] * m[:, :n].astype(jnp.float32)
        vals = jnp.broadcast_to(w[:, :, None], c[:, :n].shape[:3])
        return FM.scatter_cells(g, c[:, :n].reshape(c.shape[0], -1, 2), vals.reshape(c.shape[0], -1))

    pair("  phi_c (scatter)", V(lambda c, m: F.candidate_term(params, mcfg, c, m)), cand_new, (cand, cm))
    pair("  phi_v (speed)",
         V(lambda s, v: F._norm(g.centres().astype(jnp.float32) - s) <= v * mcfg.horizon),
         V(lambda s, v: FM.speed_cells(g, s, v * mcfg.horizon)), (start, pers[1]))

    def dmin_old(nb, nm, dd):
        pos, seen = F._last_seen(nb, nm)
        dist = F._norm(g.centres().astype(jnp.float32)[:, :, None, :] - pos[None, None])
        return jnp.any((dist <= dd) & seen, axis=-1)

    def dmin_new(nb, nm, dd):
        pos, seen = F._last_seen(nb, nm)
        return FM.near_neighbour_cells(g, pos, seen, dd)

    pair("  phi_dmin (min distance)", V(dmin_old), V(dmin_new), (q["nbr"], q["nbr_mask"], pers[2]))
    lin = V(lambda s, de, ll: F.linearity_cells(mcfg, s, de, ll))
    pair("  phi_l (linearity, unchanged)", lin, lin, (start, dest, pers[0]))
    obst = (q["seg"], q["seg_mask"], q["circ"], q["circ_mask"])
    pair("  phi_o (obstacles; univ has none)", V(lambda *a: F.obstacle_cells(mcfg, *a)),
         lambda *a: FM.blocked_cells(mcfg, *a), obst)
    dh = data.tile(data.load("hotel", "pfmap"), B)
    obst_h = tuple(jnp.asarray(dh["q"][k]) for k in ("seg", "seg_mask", "circ", "circ_mask"))
    pair("  phi_o (obstacles, hotel)", V(lambda *a: F.obstacle_cells(mcfg, *a)),
         lambda *a: FM.blocked_cells(mcfg, *a), obst_h)


def map_row(d, B, reps, rows, name="map (personality + eq. 14 + eq. 13)"):
    """``bench.py``'s map stage (``_maps_from_arrays``) against ``fast_query_maps``."""
    params = jax.tree.map(jnp.asarray, d["params"])
    mcfg = d["cfg"].map
    q = {k: jnp.asarray(v) for k, v in d["q"].items()}
    cand, cm = jnp.asarray(d["cand"]), jnp.asarray(d["cand_mask"])
    keys = ("obs", "nbr", "nbr_mask", "hist", "hist_mask", "hist_nn", "seg", "seg_mask", "circ", "circ_mask")

    def old(qq, c, m):
        fm, dest, _ = _maps_from_arrays(params, mcfg, *(qq[k] for k in keys), c, m, qq["obs_steps"])
        return dest, fm

    return _row(rows, name, side_by_side({"old": old, "new": lambda qq, c, m: FM.fast_query_maps(params, mcfg, qq, c, m)},
                                         (q, cand, cm), reps=reps), B)


@functools.partial(jax.jit, static_argnames=("cfg",))
def _stage_inputs(params, cfg, q, cand, cand_mask):
    mcfg = cfg.map
    dest, fm = FM.fast_query_maps(params, mcfg, q, cand, cand_mask)
    cost = V(lambda w, ok: cell_cost(w, ok, params.cost_scale, temperature=cfg.cost_temperature,
                                     floor=cfg.cost_floor))(fm.weights, fm.passable)
    dist, _ = V(lambda c, t: distance_to_target(c, t, cell=mcfg.grid.cell))(cost, fm.target_ij)
    return dist, cost, q["obs"][:, -1], dest, fm.target_ij


def path_rows(d, B, reps, rows):
    params = jax.tree.map(jnp.asarray, d["params"])
    cfg = d["cfg"]
    g = cfg.map.grid
    q = {k: jnp.asarray(v) for k, v in d["q"].items()}
    dist, cost, start, dest, target = _stage_inputs(params, cfg, q, jnp.asarray(d["cand"]), jnp.asarray(d["cand_mask"]))
    args = (dist, cost, start, dest)
    if cfg.path_smoothing == "shortcut":
        name, old, new = "path + shortcut + resample", FP._old_shortcut_paths, FP.fast_shortcut_paths
    else:
        name, old, new = "path + resample", FP._old_paths, FP.fast_paths
    r = _row(rows, name, side_by_side({"old": lambda *a: old(*a, g, 12), "new": lambda *a: new(*a, g, 12)}, args,
                                      reps=reps), B)
    return r, (cost, target)


def relax_rows(cost, target, B, reps, rows, workers):
    """The references of the issue's target: one relaxation call, and ``relax_batch``."""
    import time

    relax = V(lambda c, t: distance_to_target(c, t, cell=0.2))
    res = side_by_side({"old": relax, "new": relax}, (cost, target), reps=reps)
    one = res["old"][0]
    cost_np, target_np = np.asarray(cost), np.asarray(target)
    relax_batch(cost_np, target_np, workers=workers)
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        relax_batch(cost_np, target_np, workers=workers)
        best = min(best, time.perf_counter() - t0)
    print(f"{'relaxation: one call / relax_batch':34s} {one / B * 1e6:9.2f} {best / B * 1e6:9.2f}  (reference, unchanged)")
    rows.append({"stage": "relaxation one call", "us": one / B * 1e6})
    rows.append({"stage": f"relax_batch ({workers} workers)", "us": best / B * 1e6})
    return best / B * 1e6


def chunk_rows(d, B, chunk, reps, rows, workers, label):
    """The whole per-query jitted part: one call on ``chunk`` queries, and the shipped
    ``map_chunks`` loop over the batch with ``workers`` threads (as ``predict_local``)."""
    import time

    params = jax.tree.map(jnp.asarray, d["params"])
    cfg = d["cfg"]
    dc = data.tile(d, chunk)
    qc = {k: jnp.asarray(v) for k, v in dc["q"].items()}
    args = (qc, jnp.asarray(dc["cand"]), jnp.asarray(dc["cand_mask"]))
    _row(rows, f"predict_chunk {label} (one call, {chunk})",
         side_by_side({"old": lambda *a: predict_chunk(params, cfg, *a),
                       "new": lambda *a: FP.fast_predict_chunk(params, cfg, *a)}, args, reps=reps), chunk)
    tree = (d["q"], d["cand"], d["cand_mask"])
    fns = {"old": lambda a: predict_chunk(params, cfg, *a), "new": lambda a: FP.fast_predict_chunk(params, cfg, *a)}
    best = {k: float("inf") for k in fns}
    cpu = {k: float("inf") for k in fns}
    for f in fns.values():
        map_chunks(f, tree, chunk, workers)
    for _ in range(max(2, reps // 2)):
        for k, f in fns.items():
            t0, c0 = time.perf_counter(), time.process_time()
            map_chunks(f, tree, chunk, workers)
            best[k] = min(best[k], time.perf_counter() - t0)
            cpu[k] = min(cpu[k], time.process_time() - c0)
    res = {k: (best[k], cpu[k], None) for k in fns}
    return _row(rows, f"predict_chunk {label} ({B} in {chunk}s, {workers} thr)", res, B)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--chunk", type=int, default=1024)
    ap.add_argument("--reps", type=int, default=9)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-terms", action="store_true", help="skip the per-term rows")
    ap.add_argument("--json", help="also write the rows here")
    a = ap.parse_args(argv)
    B = a.batch
    print(f"{platform.platform()}, {os.cpu_count()} CPUs, JAX {jax.__version__}; univ test queries tiled to {B}; "
          f"best of {a.reps}")
    print(f"{'stage (us/query)':34s} {'old':>9s} {'new':>9s} {'ratio':>8s}")
    rows = []
    d = data.tile(data.load("univ", "pfmap"), B)
    dp = data.tile(data.load("univ", "pfmap_plus"), B)
    if not a.no_terms:
        print(f"map terms, batch {B} in one call:")
        term_rows(d, B, a.reps, rows)
    map_row(d, B, a.reps, rows, f"map, batch {B} in one call")
    map_row(data.tile(d, a.chunk), a.chunk, a.reps, rows, f"map, one chunk of {a.chunk}")
    _, (cost, target) = path_rows(d, B, a.reps, rows)
    path_rows(dp, B, max(3, a.reps // 2), rows)
    relax_batch_us = relax_rows(cost, target, B, a.reps, rows, a.workers)
    r1 = chunk_rows(d, B, a.chunk, a.reps, rows, a.workers, "pfmap")
    chunk_rows(dp, B, a.chunk, max(3, a.reps // 2), rows, a.workers, "pfmap_plus")
    print(f"predict_chunk pfmap (threaded) / relax_batch: old {r1['old_us'] / relax_batch_us:.1f}x, "
          f"new {r1['new_us'] / relax_batch_us:.1f}x (the issue's target: whole predictor <= 3x, matching included)")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"batch": B, "chunk": a.chunk, "reps": a.reps, "rows": rows}, fh, indent=1)


if __name__ == "__main__":
    main()
