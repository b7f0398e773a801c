"""Which bundled sequences a table's tracks come from, by content: the self-matching guard.

The matching compares agents in their own frames, so a bundled sequence moved by a similarity,
renumbered, noisy or cut still finds its answers. Two stages:

1. *Positions*: positions rounded to 1 cm are hash-joined with each bundled sequence's.
2. *Shapes*: the most curved ``SEG``-point segment of each input agent (``QUERIES``), in its
   own frame, is looked up among the bundled segments' shapes (mirrored too); each near shape
   gives a similarity (Umeyama) kept when, refitted, it carries ``CHECK_FRACTION`` of the rows
   around the query onto bundled rows (``MATCH_TOL_M``) of ``MIN_AGENTS`` agents or more, at a
   unit's scale (``UNITS_M``).

An input agent belongs to a sequence when at least ``OVERLAP_MIN_POSITIONS`` of its distinct
positions, and ``OVERLAP_MIN_FRACTION`` of them, are the sequence's. Pass ``to_model_rate``'s
table. Measured: ``experiments/overlap_guard.py`` (``results/overlap_guard.md``). Host-side."""
from __future__ import annotations

import functools
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd

from pfmap_jax.data.parsing import COLUMNS
from pfmap_jax.data.readers import data_root


OVERLAP_RESOLUTION = 0.01  # metres: positions compared on a 1 cm grid (TrajNet++ rounds to 2 decimals)
OVERLAP_MIN_POSITIONS = 8  # an agent counts with at least this many distinct positions found ...
OVERLAP_MIN_FRACTION = 0.2  # ... that are at least this fraction of its distinct positions

SEG = 12  # points of a track segment whose shape is compared
MIN_CHORD_M = 1.0  # bundled segments shorter than this (standing, shuffling) have no reliable shape
QUERIES = 24  # input segments looked up (the most curved, one per agent)
CANDIDATES = 6  # bundled shapes tried per query (and per mirror image)
MAX_AGENTS = 2000  # agents of the input whose segments are ranked (evenly spread over its ids)
CHECK_STEPS = 12  # steps before and after a query whose rows check a candidate transform
MATCH_TOL_M = 0.25  # metres (bundled units): a moved input row matches a bundled row this near
MIN_CHECKED = 12  # rows a check needs, besides the query's own
ROUGH_ROWS = 64  # rows of a first, cheap look at a candidate
ROUGH_FRACTION = 0.3  # share of the checked rows a candidate must match before it is refitted
REFITS = 2  # least-squares refits on the pairs matched
CHECK_FRACTION = 0.75  # share of the checked rows matched after the refits (other sequences: at most 0.6)
MIN_AGENTS = 3  # agents among them (two walking side by side have look-alikes at another scale)
UNITS_M = (1.0, 0.1, 0.01, 0.001, 1000.0, 0.3048, 0.9144, 0.0254)  # m, dm, cm, mm, km, ft, yd, in
UNIT_TOL = 0.03  # a transform's scale is a unit's within this ratio (look-alikes: 0.13, 0.24, ...)
SAME_FRAME_FRACTION = 0.99  # share of a table's rows at one bundled sequence's own positions: its coordinates

def _position_keys(x, y) -> tuple[np.ndarray, np.ndarray]:
    """(keys, ok): one int64 per position on the 1 cm grid; ok False for coordinates off the key range."""
    xi = np.rint(np.asarray(x, np.float64) / OVERLAP_RESOLUTION)
    yi = np.rint(np.asarray(y, np.float64) / OVERLAP_RESOLUTION)
    ok = np.isfinite(xi) & np.isfinite(yi) & (np.abs(xi) < 2**30) & (np.abs(yi) < 2**30)
    xi = np.where(ok, xi, 0).astype(np.int64) + 2**30
    yi = np.where(ok, yi, 0).astype(np.int64) + 2**30
    return (xi << 32) | yi, ok


def _track_step(frame, agent) -> tuple[np.ndarray, int]:
    """(order by agent then frame, the smallest frame difference inside a track; 0 if none)."""
    o = np.lexsort((frame, agent))
    same = agent[o][1:] == agent[o][:-1]
    d = np.diff(frame[o])[same]
    d = d[d > 0]
    return o, int(d.min()) if d.size else 0


def _segments(frame, agent, xy, step):
    """Segments of SEG consecutive points (rows already sorted by agent, frame): their first row
    index [N], chord length [N] and shape [N, 2 (SEG - 2)] (the inner points in the segment's frame)."""
    n = len(frame) - SEG + 1
    if step <= 0 or n <= 0:
        return np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 2 * (SEG - 2)))
    j = np.arange(n)
    ok = (agent[j + SEG - 1] == agent[j]) & (frame[j + SEG - 1] - frame[j] == (SEG - 1) * step)
    j = j[ok]
    P = xy[j[:, None] + np.arange(SEG)]  # [N, SEG, 2]
    c = P[:, -1] - P[:, 0]
    L = np.hypot(c[:, 0], c[:, 1])
    u = c / np.where(L > 0, L, 1.0)[:, None]
    d = (P[:, 1:-1] - P[:, :1]) / np.where(L > 0, L, 1.0)[:, None, None]
    along = d[..., 0] * u[:, None, 0] + d[..., 1] * u[:, None, 1]
    across = d[..., 1] * u[:, None, 0] - d[..., 0] * u[:, None, 1]
    return j, L, np.concatenate([along, across], axis=1)


class _Sequence:
    """One bundled sequence: rows by frame (for lookups) and by agent (for segments)."""

    def __init__(self, df: pd.DataFrame):
        f = df["frame"].to_numpy(np.int64)
        a = df["agent_id"].to_numpy(np.float64)
        xy = df[["x", "y"]].to_numpy(np.float64)
        bf = np.argsort(f, kind="stable")
        self.frame, self.xy = f[bf], xy[bf]
        o, self.step = _track_step(f, a)
        # each row's distance to its agent's next row (the previous one at a track's end): how
        # far it moves in a step
        d = np.hypot(*np.diff(xy[o], axis=0).T)
        nxt = np.r_[(a[o][1:] == a[o][:-1]), False]
        prv = np.r_[False, nxt[:-1]]
        move = np.where(nxt, np.r_[d, 0.0], np.where(prv, np.r_[0.0, d], 0.0))
        inv = np.empty(len(f), np.int64)
        inv[o] = np.arange(len(f))
        self.move = move[inv[bf]]
        self.seg_frame, self.seg_xy = f[o], xy[o]
        self.seg_start, L, self.shape = _segments(f[o], a[o], xy[o], self.step)
        keep = L >= MIN_CHORD_M
        self.seg_start, self.shape = self.seg_start[keep], self.shape[keep]

    def nearest(self, frame, xy) -> tuple[np.ndarray, np.ndarray]:
        """For rows at bundled frames ``frame`` [n] and positions ``xy`` [n, 2]: the distance to
        the nearest bundled row of that frame [n] (inf where it has none) and that row [n] (-1)."""
        lo = np.searchsorted(self.frame, frame, "left")
        cnt = np.searchsorted(self.frame, frame, "right") - lo
        dist = np.full(len(frame), np.inf)
        near = np.full(len(frame), -1, np.int64)
        if not cnt.sum():
            return dist, near
        r = np.repeat(np.arange(len(frame)), cnt)
        b = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt) + np.repeat(lo, cnt)
        d = np.hypot(*(self.xy[b] - xy[r]).T)
        first = np.r_[0, np.cumsum(cnt)[:-1]][cnt > 0]
        best = np.minimum.reduceat(d, first)
        has = np.flatnonzero(cnt > 0)
        dist[has] = best
        # the row reaching the minimum (the first of equals)
        arg = np.flatnonzero(d == np.repeat(dist, cnt))
        arg = arg[np.r_[True, r[arg][1:] != r[arg][:-1]]]
        near[r[arg]] = b[arg]
        return dist, near


@functools.lru_cache(maxsize=4)
def _bundled(root: str):
    """Stems of ``all/*.txt``, a frame (key, stem index) of their distinct 1 cm positions, and
    their ``_Sequence`` with every segment's shape stacked: (stems, keys, seqs, shapes [N, D]
    float32, owner [N] (sequence, segment) pairs)."""
    stems, parts, seqs = [], [], []
    for i, p in enumerate(sorted(Path(root, "all").glob("*.txt"))):
        df = pd.read_csv(p, sep=r"\s+", header=None, names=list(COLUMNS))
        keys, ok = _position_keys(df["x"].to_numpy(), df["y"].to_numpy())
        stems.append(p.stem)
        parts.append(pd.DataFrame({"key": np.unique(keys[ok]), "stem": i}))
        seqs.append(_Sequence(df))
    table = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame({"key": [], "stem": []})
    shapes = np.concatenate([s.shape for s in seqs]).astype(np.float32) if seqs else np.zeros((0, 2 * (SEG - 2)))
    owner = np.concatenate([np.stack([np.full(len(s.shape), i), np.arange(len(s.shape))], 1)
                            for i, s in enumerate(seqs)]) if seqs else np.zeros((0, 2), np.int64)
    return tuple(stems), table, seqs, shapes, owner


def _fit(X, Y, mirror: bool):
    """Least-squares similarity Y ~ X @ A.T + t (Umeyama), a reflection included when ``mirror``:
    (A [2, 2], t [2])."""
    F = np.diag([1.0, -1.0]) if mirror else np.eye(2)
    Xm = X @ F
    mx, my = Xm.mean(0), Y.mean(0)
    Xc, Yc = Xm - mx, Y - my
    var = (Xc * Xc).sum()
    if var <= 0:
        return None
    U, S, Vt = np.linalg.svd(Yc.T @ Xc)
    D = np.diag([1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D)) / var
    A = s * R @ F
    return A, my - s * R @ mx


class _Input(NamedTuple):
    """The input rows stage 2 looks at, sorted by frame."""

    frame: np.ndarray  # [n] int64
    agent: np.ndarray  # [n] float64
    xy: np.ndarray  # [n, 2]


def _moved_rows(inp: _Input, seq: _Sequence, A, t, f0, u0, step, rows):
    """Input rows ``rows`` moved into ``seq``: the distances to the nearest bundled row of the
    mapped frame and that row (``_Sequence.nearest``), rows off the frame map at distance inf."""
    df = inp.frame[rows] - f0
    on = df % step == 0
    g = u0 + (df // step) * seq.step
    dist, near = seq.nearest(np.where(on, g, -(2**62)), inp.xy[rows] @ A.T + t)
    dist[~on] = np.inf
    return dist, near


def _check(inp, seq, q_rows, fit, f0, u0, step, mirror, X, Y):
    """The transform ``fit`` refitted on what it matches around the query, when it carries the
    rows there onto the sequence (module docstring), else None."""
    lo = np.searchsorted(inp.frame, f0 - CHECK_STEPS * step, "left")
    hi = np.searchsorted(inp.frame, f0 + (SEG - 1 + CHECK_STEPS) * step, "right")
    keep = np.ones(hi - lo, bool)
    keep[q_rows - lo] = False  # the query's own rows fit by construction
    rows = lo + np.flatnonzero(keep)
    if len(rows) < MIN_CHECKED:
        return None
    few = rows[:: max(1, len(rows) // ROUGH_ROWS)]  # most candidates are wrong: a cheap first look
    if (_moved_rows(inp, seq, *fit, f0, u0, step, few)[0] < MATCH_TOL_M).mean() < ROUGH_FRACTION:
        return None
    dist, near = _moved_rows(inp, seq, *fit, f0, u0, step, rows)
    hit = dist < MATCH_TOL_M
    if hit.mean() < ROUGH_FRACTION:
        return None
    # the query's points fix the transform only roughly (noise); all the pairs it found, well:
    # refitted twice, the second time on the pairs the first refit kept
    for _ in range(REFITS):
        fit = _fit(np.concatenate([inp.xy[rows[hit]], X]), np.concatenate([seq.xy[near[hit]], Y]), mirror) or fit
        dist, near = _moved_rows(inp, seq, *fit, f0, u0, step, rows)
        hit = dist < MATCH_TOL_M
    if hit.mean() < CHECK_FRACTION:
        return None
    if len(np.unique(inp.agent[rows][hit])) < MIN_AGENTS:
        return None
    scale = np.sqrt(abs(np.linalg.det(fit[0])))
    if np.min(np.abs(np.log(scale / np.array(UNITS_M)))) > np.log1p(UNIT_TOL):
        return None
    return fit


def _shape_matches(table: pd.DataFrame, seqs, shapes, owner, skip) -> dict:
    """Stage 2 (module docstring) on the rows of ``table`` whose agents are not in ``skip``:
    {sequence index: set of matched rows (indices of ``table``)}. ``seqs``, ``shapes``, ``owner``:
    ``_bundled``'s, the shapes of the sequences compared only."""
    frame = table["frame"].to_numpy(np.int64)
    agent = table["agent_id"].to_numpy(np.float64)
    xy = table[["x", "y"]].to_numpy(np.float64)
    live = ~np.isin(agent, skip) & np.isfinite(xy).all(axis=1)
    idx = np.flatnonzero(live)
    if not len(idx) or not len(shapes):
        return {}
    ids = np.unique(agent[idx])
    if len(ids) > MAX_AGENTS:
        pick = ids[np.linspace(0, len(ids) - 1, MAX_AGENTS).astype(np.int64)]
        q_idx = idx[np.isin(agent[idx], pick)]
    else:
        q_idx = idx
    o, step = _track_step(frame[q_idx], agent[q_idx])
    q_sorted = q_idx[o]
    start, L, shape = _segments(frame[q_sorted], agent[q_sorted], xy[q_sorted], step)
    if not (L > 0).any():
        return {}
    typical = np.median(L[L > 0])
    moving = L >= 0.5 * typical
    start, shape, L = start[moving], shape[moving], L[moving]
    straight = np.concatenate([np.arange(1, SEG - 1) / (SEG - 1), np.zeros(SEG - 2)])
    # how far the inner points leave a straight walk at constant speed, in typical chords: a
    # length, so that noise (a few cm on every point) weighs less on long segments
    bend = np.linalg.norm(shape - straight, axis=1) * L / typical
    a = agent[q_sorted][start]
    best = np.lexsort((-bend, a))
    best = best[np.r_[True, a[best][1:] != a[best][:-1]]]  # the most curved segment of each agent
    best = best[np.argsort(-bend[best], kind="stable")][:QUERIES]
    queries = np.concatenate([shape[best], shape[best] * np.r_[np.ones(SEG - 2), -np.ones(SEG - 2)]])
    q = queries.astype(np.float32)
    d2 = (q * q).sum(1)[:, None] + (shapes * shapes).sum(1)[None, :] - 2 * q @ shapes.T
    c = min(CANDIDATES, d2.shape[1])
    near = np.argpartition(d2, c - 1, axis=1)[:, :c]
    near = np.take_along_axis(near, np.argsort(np.take_along_axis(d2, near, axis=1), axis=1), axis=1)
    by_frame = idx[np.argsort(frame[idx], kind="stable")]  # table rows in the order of _Input's
    inp = _Input(frame[by_frame], agent[by_frame], xy[by_frame])
    pos_of = np.empty(len(table), np.int64)
    pos_of[by_frame] = np.arange(len(by_frame))
    found, done = {}, set()
    for qi in range(len(queries)):
        b = best[qi % len(best)]
        qa = a[b]
        if qa in done:
            continue
        seg_rows = q_sorted[start[b] + np.arange(SEG)]  # table rows of the query segment
        q_rows = pos_of[seg_rows]
        X = xy[seg_rows]
        for c in near[qi]:
            si, sj = owner[c]
            seq = seqs[si]
            k0 = seq.seg_start[sj]
            Y = seq.seg_xy[k0:k0 + SEG]
            mirror = qi >= len(best)
            fit = _fit(X, Y, mirror)
            if fit is None:
                continue
            f0, u0 = frame[seg_rows[0]], seq.seg_frame[k0]
            fit = _check(inp, seq, q_rows, fit, f0, u0, step, mirror, X, Y)
            if fit is None:
                continue
            dist, _ = _moved_rows(inp, seq, *fit, f0, u0, step, np.arange(len(inp.frame)))
            got = np.flatnonzero(dist < MATCH_TOL_M)
            found.setdefault(int(si), set()).update(by_frame[got].tolist())
            done.update(np.unique(inp.agent[got]).tolist())
            break
    return found


def overlap_counts(table: pd.DataFrame, *, root=None, exclude=(), shapes: bool = True) -> pd.DataFrame:
    """Per bundled sequence with a matching agent: stem, agents, rows (those agents' input rows)
    and fraction (rows / input rows), most rows first. ``exclude``: stems not compared;
    ``shapes=False``: stage 1 alone."""
    stems, ref, seqs, shape_tab, owner = _bundled(str(root or data_root()))
    keep = [i for i, s in enumerate(stems) if s not in set(exclude)]
    ref = ref[ref["stem"].isin(keep)]
    keys, ok = _position_keys(table["x"].to_numpy(), table["y"].to_numpy())
    agents = table["agent_id"].to_numpy()
    pos = pd.DataFrame({"agent": agents[ok], "key": keys[ok]}).drop_duplicates()
    n_pos = pos.groupby("agent").size()
    hits = pos.merge(ref, on="key", how="inner").groupby(["agent", "stem"]).size().rename("hits").reset_index()
    hits["n"] = n_pos.reindex(hits["agent"]).to_numpy()
    hit = hits[(hits["hits"] >= OVERLAP_MIN_POSITIONS) & (hits["hits"] >= OVERLAP_MIN_FRACTION * hits["n"])]
    pairs = [hit[["agent", "stem"]]]
    mine = np.isin(owner[:, 0], keep)
    found = _shape_matches(table, seqs, shape_tab[mine], owner[mine], np.unique(hit["agent"])) if shapes else {}
    for si, rows in found.items():
        r = np.fromiter(rows, np.int64)
        k2, ok2 = keys[r], ok[r]
        got = pd.DataFrame({"agent": agents[r][ok2], "key": k2[ok2]}).drop_duplicates().groupby("agent").size()
        n = n_pos.reindex(got.index).to_numpy()
        good = got[(got.to_numpy() >= OVERLAP_MIN_POSITIONS) & (got.to_numpy() >= OVERLAP_MIN_FRACTION * n)]
        pairs.append(pd.DataFrame({"agent": good.index.to_numpy(), "stem": si}))
    hit = pd.concat(pairs, ignore_index=True).drop_duplicates()
    if hit.empty:
        return pd.DataFrame({"stem": pd.Series([], dtype=object), "agents": pd.Series([], dtype=np.int64),
                             "rows": pd.Series([], dtype=np.int64), "fraction": pd.Series([], dtype=np.float64)})
    rows_of = pd.Series(agents).value_counts()
    out = []
    for s, grp in hit.groupby("stem"):
        rows = int(rows_of.reindex(grp["agent"].to_numpy()).sum())
        out.append((stems[int(s)], len(grp), rows, rows / len(table)))
    res = pd.DataFrame(out, columns=["stem", "agents", "rows", "fraction"])
    return res.sort_values(["rows", "stem"], ascending=[False, True], kind="stable").reset_index(drop=True)


def bundled_frame(table: pd.DataFrame, *, root=None) -> str | None:
    """The bundled sequence (``all/*.txt`` stem) in whose own coordinates ``table`` is: the one
    whose positions, rounded to 1 cm, hold at least ``SAME_FRAME_FRACTION`` of the table's rows
    (stage 1, no transform); None when no sequence does."""
    stems, ref, *_ = _bundled(str(root or data_root()))
    keys, ok = _position_keys(table["x"].to_numpy(), table["y"].to_numpy())
    hits = pd.DataFrame({"key": keys[ok]}).merge(ref, on="key", how="inner")["stem"].value_counts()
    if hits.empty or hits.iloc[0] < SAME_FRAME_FRACTION * len(table):
        return None
    return stems[int(hits.index[0])]


def bundled_overlap(table: pd.DataFrame, *, root=None, exclude=()) -> list[str]:
    """Stems of the bundled sequences whose tracks ``table`` holds (``overlap_counts``), sorted."""
    return sorted(overlap_counts(table, root=root, exclude=exclude)["stem"])
