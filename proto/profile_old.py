"""Profile the existing map terms and path stages one by one at batch 4096 (old kernels)."""
import functools, sys, time
import jax, jax.numpy as jnp, numpy as np
sys.path.insert(0, "proto")
import data
from pfmap_jax import feature_map as fmod
from pfmap_jax.personality import personality
from pfmap_jax.destination import predict_destination
from pfmap_jax.model import query_map, predict_one, predict_chunk
from pfmap_jax.influence import neighbour_influence
from pfmap_jax.shortest_path import cell_cost, distance_to_target, extract_path, walk_path

B = int(sys.argv[1]) if len(sys.argv) > 1 else 4096
REP = 7
d = data.tile(data.load("univ"), B)
params = jax.tree.map(jnp.asarray, d["params"]); cfg = d["cfg"]; mcfg = cfg.map; g = mcfg.grid
q = {k: jnp.asarray(v) for k, v in d["q"].items()}
cand = jnp.asarray(d["cand"]); cm = jnp.asarray(d["cand_mask"])

def timeit(name, fn, *args):
    c = jax.jit(fn).lower(*args).compile()
    ts = []
    for _ in range(REP):
        t0 = time.perf_counter(); jax.block_until_ready(c(*args)); ts.append(time.perf_counter() - t0)
    print(f"{name:28s} {min(ts)/B*1e6:7.2f} us/query")
    return c(*args)

V = jax.vmap
pers = timeit("personality", V(lambda h, m, n: personality(h, m, n, f=8)), q["hist"], q["hist_mask"], q["hist_nn"])
dest = timeit("destination", V(lambda o, c, m, n: predict_destination(params, mcfg, o, c, m, n)), q["obs"], cand, cm, q["obs_steps"])
timeit("influence", V(lambda o, n, m: neighbour_influence(o, n, m, dt=mcfg.dt)), q["obs"], q["nbr"], q["nbr_mask"])
timeit("neighbour_term", V(lambda o, n, m: fmod.neighbour_term(params, mcfg, o, n, m)), q["obs"], q["nbr"], q["nbr_mask"])
timeit("candidate_term", V(lambda c, m: fmod.candidate_term(params, mcfg, c, m)), cand, cm)
timeit("linearity", V(lambda o, de, l: fmod.linearity_cells(mcfg, o[-1], de, l)), q["obs"], dest, pers[0])
timeit("obstacles", V(lambda s, sm, c, ccm: fmod.obstacle_cells(mcfg, s, sm, c, ccm)), q["seg"], q["seg_mask"], q["circ"], q["circ_mask"])
def dmin(nbr, m, dd):
    pos, seen = fmod._last_seen(nbr, m)
    centres = g.centres().astype(jnp.float32)
    dist = fmod._norm(centres[:, :, None, :] - pos[None, None])
    return jnp.any((dist <= dd) & seen, axis=-1)
timeit("min_distance", V(dmin), q["nbr"], q["nbr_mask"], pers[2])
timeit("query_map", V(lambda qq, c, m: query_map(params, mcfg, qq, c, m)), q, cand, cm)
pred, fm = jax.jit(V(lambda qq, c, m: predict_one(params, cfg, qq, c, m)))(q, cand, cm)
cost = V(lambda w, p: cell_cost(w, p, params.cost_scale))(fm.weights, fm.passable)
dist, _ = jax.jit(V(lambda c, t: distance_to_target(c, t, cell=g.cell)))(cost, fm.target_ij)
start = q["obs"][:, -1]
def path(dd, c, s, t):
    si, sj, _ = g.cell_of(s); ti, tj, _ = g.cell_of(t)
    return extract_path(dd, c, jnp.stack([si, sj]), jnp.stack([ti, tj]), cell=g.cell)
cells, length, reached = timeit("extract_path", V(path), dist, cost, start, dest)
timeit("walk_path", V(lambda c, l, s, t: walk_path(c, l, s, t, g, 12)), cells, length, start, dest)
timeit("relax (single call)", V(lambda c, t: distance_to_target(c, t, cell=g.cell)), cost, fm.target_ij)
timeit("predict_chunk", lambda qq, c, m: predict_chunk(params, cfg, qq, c, m), q, cand, cm)
print("path length max/mean", int(length.max()), float(length.mean()))
