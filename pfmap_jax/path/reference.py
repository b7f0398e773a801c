"""Independent references for the path stage: a NumPy + heapq Dijkstra and SciPy's (no JAX).

Same model as the JAX path stage (METHOD.md s.5): 8-connected grid, stepping from cell a
into neighbour b costs ``|a - b|`` (metres) times the entering cost of b; impassable cells
cannot be entered. Written from the spec in float64, not from the JAX code, and importing
none of it: the tests and ``harness.bench`` check the JAX relaxation against these.
Host-side; never imported by the model.
"""
from __future__ import annotations

import functools
import heapq
import math

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

NEIGHBOURS = [(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if (di, dj) != (0, 0)]


def cell_cost_np(weights, passable, scale=1.0, temperature=10.0, floor=0.05):
    """``floor + scale * log(1 + exp(-w / temperature))``; ``inf`` where impassable."""
    w = np.asarray(weights, dtype=np.float64)
    blocked = ~np.asarray(passable, bool) | np.isnan(w) | (w == -np.inf)
    with np.errstate(invalid="ignore", over="ignore"):
        wf = np.where(np.isfinite(w), w, np.where(w > 0, 1e4, -1e4))
        c = floor + scale * np.logaddexp(0.0, -wf / temperature)
    return np.where(blocked, np.inf, c)


def dijkstra_to_target(cost, target, cell=0.2):
    """Cost-to-go to ``target`` from every cell. cost [H, W] (inf = impassable) -> [H, W].

    Runs Dijkstra from the target over reversed edges: the edge a -> b costs
    ``len(a, b) * cost[b]``, so settling b relaxes each neighbour a with that amount.
    """
    cost = np.asarray(cost, dtype=np.float64)
    h, w = cost.shape
    dist = np.full((h, w), np.inf)
    ti, tj = int(target[0]), int(target[1])
    dist[ti, tj] = 0.0
    done = np.zeros((h, w), bool)
    heap = [(0.0, ti, tj)]
    while heap:
        d, bi, bj = heapq.heappop(heap)
        if done[bi, bj]:
            continue
        done[bi, bj] = True
        if not np.isfinite(cost[bi, bj]):
            continue  # b cannot be entered, so nothing reaches the target through it
        for di, dj in NEIGHBOURS:
            ai, aj = bi + di, bj + dj
            if 0 <= ai < h and 0 <= aj < w and not done[ai, aj]:
                nd = d + cell * math.hypot(di, dj) * cost[bi, bj]
                if nd < dist[ai, aj]:
                    dist[ai, aj] = nd
                    heapq.heappush(heap, (nd, ai, aj))
    return dist


def dijkstra_from_terminal(cost, terminal, cell=0.2):
    """Cost-to-go with a terminal cost: ``V(a) = min_e [path cost(a -> e) + terminal(e)]``.

    cost [H, W] (inf = cannot be entered), terminal [H, W] (inf = cannot stop there) -> [H, W].
    Dijkstra from every cell at once: each starts at its terminal cost (the cost of stopping
    there), and settling b offers each neighbour a the step into b plus b's value.
    """
    cost = np.asarray(cost, dtype=np.float64)
    h, w = cost.shape
    dist = np.array(terminal, dtype=np.float64)
    done = np.zeros((h, w), bool)
    heap = [(float(dist[i, j]), i, j) for i in range(h) for j in range(w) if np.isfinite(dist[i, j])]
    heapq.heapify(heap)
    while heap:
        d, bi, bj = heapq.heappop(heap)
        if done[bi, bj] or d > dist[bi, bj]:
            continue
        done[bi, bj] = True
        if not np.isfinite(cost[bi, bj]):
            continue  # b cannot be entered: nobody reaches b's terminal through it
        for di, dj in NEIGHBOURS:
            ai, aj = bi + di, bj + dj
            if 0 <= ai < h and 0 <= aj < w and not done[ai, aj]:
                nd = d + cell * math.hypot(di, dj) * cost[bi, bj]
                if nd < dist[ai, aj]:
                    dist[ai, aj] = nd
                    heapq.heappush(heap, (nd, ai, aj))
    return dist


def path_cost(cells, cost, cell=0.2):
    """Total cost of walking ``cells`` [n, 2] (start included, its cost not paid)."""
    cells = np.asarray(cells)
    total = 0.0
    for (ai, aj), (bi, bj) in zip(cells[:-1], cells[1:]):
        total += cell * math.hypot(int(bi) - int(ai), int(bj) - int(aj)) * float(cost[bi, bj])
    return total


def resample_np(verts, p):
    """Points at arc fractions 1/p .. p/p along the polyline ``verts`` [M, 2] (plain loop)."""
    verts = np.asarray(verts, dtype=np.float64)
    seg = [math.dist(a, b) for a, b in zip(verts[:-1], verts[1:])]
    total = sum(seg)
    out = []
    for q in range(1, p + 1):
        t = total * q / p
        acc = 0.0
        pt = verts[-1]
        for k, L in enumerate(seg):
            if L > 0 and acc + L >= t - 1e-12:
                f = min(max((t - acc) / L, 0.0), 1.0)
                pt = verts[k] + f * (verts[k + 1] - verts[k])
                break
            acc += L
        out.append(pt if total > 0 else verts[0])
    return np.array(out)


@functools.lru_cache(maxsize=8)
def _edge_pattern(h: int, w: int):
    """Reversed 8-connected edges of an H x W grid: (src b, dst a, unit length) over all d.

    Stepping a -> b (b = a + offset) costs ``|a - b| * cost[b]``; the reversed edge
    b -> a carries that weight, so Dijkstra *from the target* gives the cost-to-go.
    """
    ii, jj = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    src, dst, unit = [], [], []
    for di, dj in NEIGHBOURS:
        bi, bj = ii + di, jj + dj
        ok = (bi >= 0) & (bi < h) & (bj >= 0) & (bj < w)
        src.append((bi * w + bj)[ok])
        dst.append((ii * w + jj)[ok])
        unit.append(np.full(int(ok.sum()), math.hypot(di, dj)))
    return np.concatenate(src), np.concatenate(dst), np.concatenate(unit)


def scipy_distance(cost, target_ij, cell: float = 0.2):
    """Cost-to-go [H, W] by ``scipy.sparse.csgraph.dijkstra`` (graph built here, float64)."""
    h, w = cost.shape
    src, dst, unit = _edge_pattern(h, w)
    c = np.asarray(cost, np.float64).reshape(-1)[src]
    ok = np.isfinite(c)  # impassable b: no edge enters it (so none leaves it reversed)
    g = csr_matrix((cell * unit[ok] * c[ok], (src[ok], dst[ok])), shape=(h * w, h * w))
    t = int(target_ij[0]) * w + int(target_ij[1])
    return dijkstra(g, directed=True, indices=t).reshape(h, w)
