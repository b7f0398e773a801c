"""The self-matching guard (``pfmap_jax.data.overlap``): what it recognises, what it wrongly
flags, and what it costs.

    python experiments/overlap_guard.py [--trials 30] [--out results]

1. Every bundled sequence under each transformation the matching is blind to (rotation and
   translation, mirror, cm, mm, shifted frames, renumbered agents, 3 cm noise, all at once),
   on its first 400 frames: whether the sequence is found, the share of its agents with 8
   positions or more that are, and any other sequence flagged.
2. Random trials per sequence: a random window of its frames (200, 400, 1000 frames or all),
   half or all of its agents, a random similarity (any angle, mirrored or not, metres, cm or
   mm, any shift), noise of 0, 1 or 3 cm, frames shifted, ids renumbered. Found: the sequence
   is among the flagged; false: another sequence is flagged (compared with all eight). The
   same trials compared with the other seven only (``exclude``) count false positives on
   files that hold none of the compared data.
3. Files that hold no bundled data: each sequence against the other seven (as is and moved),
   parts of two or three agents against the other seven (where look-alikes are: two or three
   people walking together resemble others at another scale), Grand Central (as read at
   1.25 Hz, and at 0.4 s, the table predict's guard sees), and pedestrian-like random walks.
4. Time: the median of 3 calls of stage 1 alone (positions: the guard before shapes) and of
   both stages, on Grand Central at 0.4 s and on students001.

Writes results/overlap_guard.md and results/overlap_guard.csv (the trials).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import pandas as pd

from pfmap_jax.data.formats import read_tracks
from pfmap_jax.data.gc import gc_file
from pfmap_jax.data.overlap import overlap_counts
from pfmap_jax.data.rates import to_model_rate
from pfmap_jax.data.readers import data_root, read_trajectories

STEMS = sorted(p.stem for p in (data_root() / "all").glob("*.txt"))
MOVES = {
    "rotated 37 deg, shifted (120, -45) m": dict(angle=np.radians(37), shift=(120.0, -45.0)),
    "mirrored": dict(mirror=True, angle=1.0, shift=(3.0, -4.0)),
    "in cm": dict(scale=100.0, angle=0.3),
    "in mm": dict(scale=1000.0, shift=(-20.0, 8.0)),
    "frames shifted": dict(frames=123457, angle=0.7),
    "agents renumbered": dict(relabel=True, angle=-2.0),
    "3 cm noise": dict(noise=0.03, angle=0.7, shift=(120.0, -45.0)),
    "all at once": dict(angle=-2.2, shift=(-50.0, 7.0), mirror=True, scale=100.0, noise=0.03, frames=-777,
                        relabel=True),
}


def move(df, rng, *, angle=0.0, shift=(0.0, 0.0), mirror=False, scale=1.0, noise=0.0, frames=0, relabel=False):
    c, s = np.cos(angle), np.sin(angle)
    xy = df[["x", "y"]].to_numpy() * ([1.0, -1.0] if mirror else 1.0)
    xy = (xy @ np.array([[c, -s], [s, c]]).T + shift + rng.normal(0.0, noise, xy.shape)) * scale
    out = df.assign(x=xy[:, 0], y=xy[:, 1], frame=df["frame"] + frames)
    if relabel:
        ids = out["agent_id"].unique()
        out["agent_id"] = out["agent_id"].map(dict(zip(ids, rng.permutation(len(ids)) + 9000.0)))
    return out.sort_values(["frame", "agent_id"], kind="stable").reset_index(drop=True)


def eligible(df) -> int:
    return int((df.drop_duplicates(["agent_id", "x", "y"]).groupby("agent_id").size() >= 8).sum())


def timed(fn, n=3):
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts)), out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=30)
    ap.add_argument("--out", default="results")
    args = ap.parse_args()
    out = Path(args.out)
    data = {s: read_trajectories(data_root() / "all" / f"{s}.txt") for s in STEMS}
    overlap_counts(data[STEMS[0]].head(20))  # the bundled index, built once
    rng = np.random.default_rng(0)
    md = ["# The self-matching guard", "", "Written by `experiments/overlap_guard.py` (`pfmap_jax.data.overlap`).", ""]

    md += ["## 1. Each transformation, first 400 frames of each sequence", "",
           "Found: share of the agents with at least 8 positions that the guard assigns to the sequence; "
           "other: any other sequence flagged.", "",
           "| transformation | " + " | ".join(STEMS) + " |", "|---|" + "---|" * len(STEMS)]
    for name, kw in MOVES.items():
        cells = []
        for s in STEMS:
            part = data[s][data[s]["frame"] < data[s]["frame"].min() + 400]
            c = overlap_counts(move(part, rng, **kw))
            got = c[c["stem"] == s]
            share = got["agents"].iloc[0] / eligible(part) if len(got) else 0.0
            other = sorted(set(c["stem"]) - {s})
            cells.append(f"{min(share, 1.0):.2f}" + (f" (+{', '.join(other)})" if other else ""))
        md.append(f"| {name} | " + " | ".join(cells) + " |")

    rows = []
    for s in STEMS:
        df = data[s]
        for t in range(args.trials):
            span = [200, 400, 1000, None][t % 4]
            f0 = df["frame"].min() if span is None else rng.choice(df["frame"].unique()[:-span // 10 or None])
            part = df if span is None else df[(df["frame"] >= f0) & (df["frame"] < f0 + span)]
            if t % 2:
                ids = part["agent_id"].unique()
                part = part[part["agent_id"].isin(rng.choice(ids, max(1, len(ids) // 2), replace=False))]
            kw = dict(angle=rng.uniform(0, 2 * np.pi), mirror=bool(rng.integers(2)),
                      scale=float(rng.choice([1.0, 100.0, 1000.0])), shift=rng.uniform(-200, 200, 2),
                      noise=float(rng.choice([0.0, 0.01, 0.03])), frames=int(rng.integers(-5000, 5000)), relabel=True)
            moved = move(part, rng, **kw)
            found = set(overlap_counts(moved)["stem"])
            alone = set(overlap_counts(moved, exclude=(s,))["stem"])
            rows.append({"stem": s, "frames": span or "all", "agents": part["agent_id"].nunique(),
                         "max_together": int(part.groupby("frame").size().max()), "rows": len(part),
                         "mirror": kw["mirror"], "scale": kw["scale"], "noise_m": kw["noise"],
                         "found": s in found, "false": bool(found - {s}), "false_alone": bool(alone)})
    trials = pd.DataFrame(rows)
    out.mkdir(parents=True, exist_ok=True)
    trials.to_csv(out / "overlap_guard.csv", index=False)
    md += ["", f"## 2. Random trials ({args.trials} per sequence, {len(trials)} in all: `overlap_guard.csv`)", "",
           "| sequence | found | another flagged | flagged with its own data left out |", "|---|---|---|---|"]
    for s, g in trials.groupby("stem"):
        md.append(f"| {s} | {g['found'].sum()} / {len(g)} | {g['false'].sum()} | {g['false_alone'].sum()} |")
    md.append(f"| all | {trials['found'].sum()} / {len(trials)} | {trials['false'].sum()} | "
              f"{trials['false_alone'].sum()} |")
    miss = trials[~trials["found"]]
    if len(miss):
        md += ["", "Missed trials: " + "; ".join(
            f"{r.stem} ({r.frames} frames, {r.agents} agents, at most {r.max_together} together, noise "
            f"{r.noise_m * 100:g} cm)" for r in miss.itertuples()) + "."]
    md += ["", "By noise: " + ", ".join(f"{n * 100:g} cm {g['found'].mean():.1%} found"
                                        for n, g in trials.groupby("noise_m")) + "."]

    md += ["", "## 3. Files holding no compared data", "", "| input | flagged |", "|---|---|"]
    for s in STEMS:
        a = sorted(overlap_counts(data[s], exclude=(s,))["stem"])
        b = sorted(overlap_counts(move(data[s], rng, **MOVES["all at once"]), exclude=(s,))["stem"])
        md.append(f"| {s}, against the other seven (as is / moved) | {', '.join(a) or 'none'} / "
                  f"{', '.join(b) or 'none'} |")
    small = flagged = 0
    for s in STEMS:  # look-alikes: parts of two or three agents, where stage 2's rules bite
        ids = data[s]["agent_id"].unique()
        for lo in range(0, min(len(ids), 150), 3):
            for k in (2, 3):
                part = data[s][data[s]["agent_id"].isin(ids[lo:lo + k])]
                kw = dict(mirror=bool(rng.integers(2)), angle=rng.uniform(0, 2 * np.pi), shift=(3.0, 4.0))
                flagged += bool(len(overlap_counts(move(part, rng, **kw), exclude=(s,))))
                small += 1
    md.append(f"| {small} parts of 2 or 3 agents (every third agent of each sequence with its next one or two, "
              f"moved at random), against the other seven | {flagged} flagged |")
    gc = read_tracks(gc_file(), fps=1.25)
    gc_model = to_model_rate(gc)[0]
    for name, table in (("Grand Central, 1.25 Hz as read", gc.table), ("Grand Central at 0.4 s", gc_model)):
        md.append(f"| {name} ({len(table)} rows) | {', '.join(sorted(overlap_counts(table)['stem'])) or 'none'} |")
    n, steps = 2000, 30
    head = rng.uniform(0, 2 * np.pi, n)
    turn = np.cumsum(rng.normal(0, 0.15, (n, steps)), axis=1) + head[:, None]
    pos = rng.uniform(0, 15, (n, 1, 2)) + np.cumsum(0.5 * np.stack([np.cos(turn), np.sin(turn)], -1), axis=1)
    walks = pd.DataFrame({"frame": (rng.integers(0, 500, n)[:, None] * 10 + 10 * np.arange(steps)).ravel(),
                          "agent_id": np.repeat(np.arange(n, dtype=float), steps),
                          "x": pos[..., 0].ravel(), "y": pos[..., 1].ravel()})
    md.append(f"| {n} random walks of {steps} steps in a 15 m square | "
              f"{', '.join(sorted(overlap_counts(walks)['stem'])) or 'none'} |")

    md += ["", "## 4. Time (median of 3 calls, seconds; 2 shared CPUs, noisy)", "",
           "| input | rows | positions only | positions and shapes |", "|---|---|---|---|"]
    for name, table in (("Grand Central at 0.4 s", gc_model), ("students001", data["students001"]),
                        ("crowds_zara01, first 400 frames, moved", move(data["crowds_zara01"][
                            data["crowds_zara01"]["frame"] < 400], rng, **MOVES["all at once"]))):
        t1, _ = timed(lambda: overlap_counts(table, shapes=False))
        t2, _ = timed(lambda: overlap_counts(table))
        md.append(f"| {name} | {len(table)} | {t1:.2f} | {t2:.2f} |")
    md += ["", "The guard runs once per `pfmap predict` of a method with a database (sim1, simk, pfmap, "
           "pfmap_plus); constant velocity and linear skip it. On Grand Central it adds the difference of the "
           "two columns to a run whose cvm host work alone is 8 s (`predict_gc.md`) and whose data-driven "
           "methods take minutes.", ""]
    (out / "overlap_guard.md").write_text("\n".join(md))
    print("\n".join(md))


if __name__ == "__main__":
    main()
