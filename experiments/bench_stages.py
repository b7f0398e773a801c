"""Each map term, the map stage, the path stage and the whole per-query predictor: the
per-agent kernels (vmapped: what the predictor ran before issue 14) against the batch
layouts it runs now, side by side in one process. Writes results/stages.md and stages.csv.

    python experiments/bench_stages.py [--batch 4096] [--chunk 1024] [--reps 9] [--out results]
    python experiments/bench_stages.py --render   # stages.md again from stages.json (no timing)

Queries: the univ test split with the shipped models' matched candidates (pfmap, and
"pfmap_plus": the former pfmap_plus, pfmap with ``PLUS_OPTIONS``, whose path is shortcut), tiled to the batch as ``pfmap bench`` does; hotel's queries for the obstacle
term (univ has none). Every function is compiled first; then the functions of a row are
called in turn, ``reps`` rounds, and each figure is the median round (wall time over all
threads; process CPU time beside it). The machine may be shared: compare within a row (the
ratio of two medians measured interleaved), not across runs. Every row also checks that
old and new give the same bits.
"""
from __future__ import annotations

import argparse
import csv
import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from pfmap_jax.data.windows import WindowConfig, scene_batch
from pfmap_jax.maps import batch_terms as BT
from pfmap_jax.maps import feature_map as F
from pfmap_jax.maps.batch import batch_personality, batch_query_map
from pfmap_jax.maps.destination import predict_destination
from pfmap_jax.maps.personality import personality
from pfmap_jax.maps.query import query_map
from pfmap_jax.methods import Context
from pfmap_jax.methods.pfmap import PLUS_OPTIONS, model_from_context
from pfmap_jax.models.pfmap import predict_chunk, predict_one
from pfmap_jax.path.batch_shortcut import batch_shortcut_paths, per_agent_shortcut_paths
from pfmap_jax.path.batch_walk import batch_paths, per_agent_paths
from pfmap_jax.path.cost import cell_cost
from pfmap_jax.path.host import relax_batch
from pfmap_jax.path.relax import distance_to_target
from pfmap_jax.threads import map_chunks
from pfmap_jax.types import query_arrays

V = jax.vmap
ROOT = Path(__file__).resolve().parents[1]


def load(scene: str, method: str, n: int):
    """(params, cfg, q, cand, cand_mask) of a scene's test queries tiled to n rows (device)."""
    window = WindowConfig(pred_len=12)
    batch = scene_batch(scene, "test", window)
    opts = PLUS_OPTIONS if method == "pfmap_plus" else ()
    model = model_from_context(Context(window=window, scene=scene, options=opts), "pfmap")
    cand, mask, _ = model.candidates(batch)
    idx = np.arange(n) % batch.size
    q = jax.tree.map(lambda a: jnp.asarray(np.asarray(a)[idx]), query_arrays(batch))
    return (jax.tree.map(jnp.asarray, model.params), model.cfg, q, jnp.asarray(np.asarray(cand, np.float32)[idx]),
            jnp.asarray(np.asarray(mask)[idx]))


def interleaved(fns: dict, reps: int):
    """{name: (median wall s, median cpu s, output)}: every fn (no arguments) called in turn."""
    out = {k: jax.block_until_ready(f()) for k, f in fns.items()}  # warm-up
    wall = {k: [] for k in fns}
    cpu = {k: [] for k in fns}
    for _ in range(reps):
        for k, f in fns.items():
            t0, c0 = time.perf_counter(), time.process_time()
            jax.block_until_ready(f())
            wall[k].append(time.perf_counter() - t0)
            cpu[k].append(time.process_time() - c0)
    return {k: (statistics.median(wall[k]), statistics.median(cpu[k]), out[k]) for k in fns}


def compiled(fn, *args):
    """``fn`` jitted and compiled for ``args``, as a function of no arguments."""
    c = jax.jit(fn).lower(*args).compile()
    return lambda: c(*args)


def same_bits(a, b) -> bool:
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    return len(la) == len(lb) and all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(la, lb))


class Table:
    def __init__(self):
        self.rows = []

    def pair(self, group, stage, old, new, n, reps, note=""):
        r = interleaved({"old": old, "new": new}, reps)
        (wo, co, oo), (wn, cn, on) = r["old"], r["new"]
        row = {"group": group, "stage": stage, "queries": n, "old_us": wo / n * 1e6, "new_us": wn / n * 1e6,
               "ratio": wo / wn, "old_cpu_us": co / n * 1e6, "new_cpu_us": cn / n * 1e6,
               "same_bits": same_bits(oo, on), "note": note}
        self.rows.append(row)
        print(f"{stage:44s} {row['old_us']:9.2f} {row['new_us']:9.2f} {row['ratio']:6.2f}x  bits "
              f"{'same' if row['same_bits'] else 'DIFFER'}", flush=True)
        return row


def term_rows(t: Table, d, dh, reps):
    params, cfg, q, cand, cm = d
    mcfg, g, B = cfg.map, cfg.map.grid, q.obs.shape[0]
    pers = jax.jit(V(lambda h, m, n: personality(h, m, n, f=8)))(q.hist, q.hist_mask, q.hist_nn)
    dest = jax.jit(V(lambda o, c, m, n: predict_destination(params, mcfg, o, c, m, n)))(q.obs, cand, cm, q.obs_steps)
    start = q.obs[:, -1]
    grp = f"map terms (batch {B}, one call)"

    t.pair(grp, "personality (l, v, d)", compiled(V(lambda h, m, n: personality(h, m, n, f=8)), q.hist, q.hist_mask,
                                                  q.hist_nn),
           compiled(lambda h, m, n: batch_personality(h, m, n, f=8), q.hist, q.hist_mask, q.hist_nn), B, reps)

    def nb_new(o, n, m):
        K, f = n.shape[1], n.shape[2]
        imp = V(lambda a, b, c: BT.neighbour_imp(a, b, c, dt=mcfg.dt))(o, n, m)
        decay = params.nbr_decay ** jnp.arange(f - 1, -1, -1, dtype=jnp.float32)
        vals = jnp.where(m, -params.nbr_scale * decay[None] * imp, 0.0)
        return BT.scatter_cells(g, n.reshape(-1, K * f, 2), vals.reshape(-1, K * f))

    args = (q.obs, q.nbr, q.nbr_mask)
    t.pair(grp, "phi_in (Imp + scatter)", compiled(V(lambda o, n, m: F.neighbour_term(params, mcfg, o, n, m)), *args),
           compiled(nb_new, *args), B, reps)

    def cand_new(c, m):
        n = mcfg.n_candidates
        w = params.cand_w[:n][None] * m[:, :n].astype(jnp.float32)
        vals = jnp.broadcast_to(w[:, :, None], c[:, :n].shape[:3])
        return BT.scatter_cells(g, c[:, :n].reshape(c.shape[0], -1, 2), vals.reshape(c.shape[0], -1))

    t.pair(grp, "phi_c (scatter)", compiled(V(lambda c, m: F.candidate_term(params, mcfg, c, m)), cand, cm),
           compiled(cand_new, cand, cm), B, reps)
    t.pair(grp, "phi_v (disc around the start)",
           compiled(V(lambda s, v: F._norm(g.centres().astype(jnp.float32) - s) <= v * mcfg.horizon), start, pers.v),
           compiled(V(lambda s, v: BT.speed_cells(g, s, v * mcfg.horizon)), start, pers.v), B, reps)

    def dmin_old(nb, nm, dd):
        pos, seen = F._last_seen(nb, nm)
        dist = F._norm(g.centres().astype(jnp.float32)[:, :, None, :] - pos[None, None])
        return jnp.any((dist <= dd) & seen, axis=-1)

    def dmin_new(nb, nm, dd):
        pos, seen = F._last_seen(nb, nm)
        return BT.near_neighbour_cells(g, pos, seen, dd)

    args = (q.nbr, q.nbr_mask, pers.d)
    t.pair(grp, "phi_dmin (discs around neighbours)", compiled(V(dmin_old), *args), compiled(V(dmin_new), *args), B,
           reps)
    lin = V(lambda s, de, ll: F.linearity_cells(mcfg, s, de, ll))
    t.pair(grp, "phi_l (linearity; the same kernel)", compiled(lin, start, dest, pers.l),
           compiled(lin, start, dest, pers.l), B, reps, "unchanged: both columns run one kernel")
    for name, qq in (("univ: no obstacles", q), ("hotel: segments and circles", dh[2])):
        obst = (qq.seg, qq.seg_mask, qq.circ, qq.circ_mask)
        t.pair(grp, f"phi_o (obstacles, {name})", compiled(V(lambda *a: F.obstacle_cells(mcfg, *a)), *obst),
               compiled(lambda *a: BT.blocked_cells(mcfg, *a), *obst), B, reps)


def map_row(t: Table, d, reps, label):
    params, cfg, q, cand, cm = d
    mcfg = cfg.map
    old = compiled(lambda qq, c, m: V(lambda a, b, e: query_map(params, mcfg, a, b, e))(qq, c, m)[:2], q, cand, cm)
    new = compiled(lambda qq, c, m: batch_query_map(params, mcfg, qq, c, m)[:2], q, cand, cm)
    return t.pair("stages", f"map: personality + eq. 14 + eq. 13 ({label})", old, new, q.obs.shape[0], reps)


def path_inputs(d):
    params, cfg, q, cand, cm = d
    g = cfg.map.grid

    def run(qq, c, m):
        fm, dest, _ = batch_query_map(params, cfg.map, qq, c, m)
        cost = V(lambda w, ok: cell_cost(w, ok, params.cost_scale, temperature=cfg.cost_temperature,
                                         floor=cfg.cost_floor))(fm.weights, fm.passable)
        dist, _ = V(lambda c_, t_: distance_to_target(c_, t_, cell=g.cell))(cost, fm.target_ij)
        return dist, cost, qq.obs[:, -1], dest, fm.target_ij

    return jax.jit(run)(q, cand, cm)


def path_row(t: Table, d, ins, reps):
    cfg = d[1]
    g, p = cfg.map.grid, cfg.map.horizon
    args = ins[:4]
    if cfg.path_smoothing == "shortcut":
        name, old, new = "path: descent + shortcut + walk (pfmap_plus)", per_agent_shortcut_paths, batch_shortcut_paths
    else:
        name, old, new = "path: descent + walk (pfmap)", per_agent_paths, batch_paths
    return t.pair("stages", name, compiled(lambda *a: old(*a, g, p), *args), compiled(lambda *a: new(*a, g, p), *args),
                  args[0].shape[0], reps)


def relax_rows(ins, reps, workers):
    """The relaxation, unchanged (the issue's yardstick): one call, and ``relax_batch``."""
    cost, target = ins[1], ins[4]
    B = cost.shape[0]
    one = interleaved({"one": compiled(V(lambda c, t: distance_to_target(c, t, cell=0.2)), cost, target)}, reps)
    cn, tn = np.asarray(cost), np.asarray(target)
    rb = interleaved({"rb": lambda: relax_batch(cn, tn, workers=workers)}, reps)
    return one["one"][0] / B * 1e6, rb["rb"][0] / B * 1e6


def predictor_rows(t: Table, d, reps, chunk, workers, label):
    params, cfg, q, cand, cm = d
    B = q.obs.shape[0]
    qc = jax.tree.map(lambda a: a[:chunk], (q, cand, cm))
    # the old predict_chunk: predict_one vmapped (compiled once, on the first call)
    old_fn = jax.jit(V(lambda a, b, e: predict_one(params, cfg, a, b, e)[0]))
    t.pair("predictor", f"predict_chunk {label} (one call of {chunk})", lambda: old_fn(*qc),
           lambda: predict_chunk(params, cfg, *qc), chunk, reps)
    host = jax.tree.map(np.asarray, (q, cand, cm))
    fns = {"old": lambda: map_chunks(lambda a: old_fn(*a), host, chunk, workers),
           "new": lambda: map_chunks(lambda a: predict_chunk(params, cfg, *a), host, chunk, workers)}
    return t.pair("predictor", f"predict_chunk {label} ({B} in chunks of {chunk}, {workers} threads)", fns["old"],
                  fns["new"], B, max(3, reps // 2))


def commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "pfmap_jax"], cwd=ROOT, capture_output=True, text=True)
        return out.stdout.strip() + (" (pfmap_jax modified)" if dirty.stdout.strip() else "")
    except OSError:
        return "unknown"


def write(rows, extra, out: Path, head: str):
    out.mkdir(parents=True, exist_ok=True)
    (out / "stages.json").write_text(json.dumps({"head": head, "rows": rows, "extra": extra}, indent=1))
    keys = ["group", "stage", "queries", "old_us", "new_us", "ratio", "old_cpu_us", "new_cpu_us", "same_bits", "note"]
    with open(out / "stages.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{r[k]:.3f}" if isinstance(r[k], float) else r[k]) for k in keys})
    lines = ["# Map and path stages: per-agent kernels (vmapped) vs the batch layouts", "",
             "Written by `experiments/bench_stages.py`; do not edit. " + head, "",
             "µs per query, median of interleaved rounds (wall; process CPU time over all threads in the last two "
             "columns). *old*: the per-agent kernel vmapped (what `predict_chunk` ran before issue 14); *new*: the "
             "batch layout `predict_chunk` runs now. *bits*: old and new outputs compared with `np.array_equal`. "
             "Where the wall time is several times the CPU time, the process was waiting for the cores (a shared "
             "machine): the CPU columns are then the steadier comparison, and the wall figures are not this "
             "machine's speed. `predict_chunk` is the per-query part of the predictor (matching excluded).", ""]
    group = None
    for r in rows:
        if r["group"] != group:
            group = r["group"]
            lines += ["", f"**{group}**", "", "| stage | old µs | new µs | old / new | old CPU µs | new CPU µs | bits |",
                      "|---|---:|---:|---:|---:|---:|---|"]
        note = f" ({r['note']})" if r["note"] else ""
        lines.append(f"| {r['stage']}{note} | {r['old_us']:.2f} | {r['new_us']:.2f} | {r['ratio']:.2f}x | "
                     f"{r['old_cpu_us']:.2f} | {r['new_cpu_us']:.2f} | {'same' if r['same_bits'] else 'DIFFER'} |")
    lines += ["", "**yardstick (the relaxation, unchanged)**", ""] + [f"- {x}" for x in extra] + [""]
    (out / "stages.md").write_text("\n".join(lines))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--chunk", type=int, default=1024)
    ap.add_argument("--reps", type=int, default=9)
    ap.add_argument("--workers", type=int, default=os.cpu_count())
    ap.add_argument("--out", default=str(ROOT / "results"))
    ap.add_argument("--render", action="store_true", help="rewrite stages.md/csv from stages.json, timing nothing")
    a = ap.parse_args(argv)
    if a.render:
        saved = json.loads((Path(a.out) / "stages.json").read_text())
        write(saved["rows"], saved["extra"], Path(a.out), saved["head"])
        return
    B = a.batch
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    head = (f"{stamp}, commit {commit()}, {platform.platform()}, {os.cpu_count()} CPUs, JAX {jax.__version__} "
            f"({jax.devices()[0].platform}); univ test queries tiled to {B}, {a.reps} rounds.")
    print(head, flush=True)
    t = Table()
    d = load("univ", "pfmap", B)
    dp = load("univ", "pfmap_plus", B)
    dh = load("hotel", "pfmap", B)
    term_rows(t, d, dh, a.reps)
    map_row(t, d, a.reps, f"batch {B} in one call")
    map_row(t, d[:2] + jax.tree.map(lambda x: x[:a.chunk], d[2:]), a.reps, f"one chunk of {a.chunk}")
    ins = path_inputs(d)
    path_row(t, d, ins, a.reps)
    path_row(t, dp, path_inputs(dp), max(3, a.reps // 2))
    one_us, rb_us = relax_rows(ins, a.reps, a.workers)
    r = predictor_rows(t, d, a.reps, a.chunk, a.workers, "pfmap")
    predictor_rows(t, dp, max(3, a.reps // 2), a.chunk, a.workers, "pfmap_plus")
    extra = [f"relaxation alone, batch {B} in one call (`distance_to_target` vmapped): {one_us:.2f} µs/query",
             f"`relax_batch` ({a.workers} threads): {rb_us:.2f} µs/query",
             f"threaded pfmap predict_chunk / relax_batch: old {r['old_us'] / rb_us:.1f}x, new {r['new_us'] / rb_us:.1f}x "
             "(wall, measured one after the other, not interleaved; the issue's target, <= 3x, is for the whole "
             "predictor with matching)"]
    for x in extra:
        print(x)
    write(t.rows, extra, Path(a.out), head)
    if not all(r["same_bits"] for r in t.rows):
        sys.exit("some rows differ (see stages.md)")


if __name__ == "__main__":
    main()
