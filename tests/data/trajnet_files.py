"""TrajNet++-style test and test_private files cut from a track table, for the tests.

Written apart from ``pfmap_jax.data.scenes``, after trajnetplusplusdataset's ``Scenes.from_rows``
(trajnetdataset/scene.py) and its writer: a scene is 21 consecutive track points of one
pedestrian (9 observed, 12 to predict), cut every ``stride`` = 2 points along the track, kept
when its frame increments have no gap over 1.5 times their median, its frames hold at least
2 x 21 rows, and its pedestrian shares a 10 m cell with another at one of them. The test file
holds every row at the observed frames of some scene (TrajNet++'s ``visible_chunk``: rows of one
scene's future can be another's observations), the private file every row at any frame of
some scene; positions rounded to 2 decimals, as TrajNet++'s writer does; scene rows first,
then tracks by frame.
"""
from __future__ import annotations

import json

import numpy as np
import pandas as pd

OBS, PRED = 9, 12


def cut_scenes(df: pd.DataFrame, *, stride: int = 2, obs: int = OBS, pred: int = PRED) -> list[dict]:
    n = obs + pred
    count = df.groupby("frame").size()
    cell = (df["x"] // 10).astype(int).astype(str) + ":" + (df["y"] // 10).astype(int).astype(str)
    shared = df.assign(cell=cell).groupby(["frame", "cell"])["agent_id"].transform("size") > 1
    close = set(zip(df["frame"][shared], df["agent_id"][shared]))
    scenes = []
    for ped, g in df.sort_values("frame").groupby("agent_id", sort=True):
        fr, x, y = g["frame"].to_numpy(), g["x"].to_numpy(), g["y"].to_numpy()
        for i in range(0, len(fr) - n + 1, stride):
            f = fr[i:i + n]
            inc = np.diff(f)
            if not np.sort(inc)[len(inc) // 2] * 1.5 > inc.max():
                continue
            if (x[i] - x[i + n - 1]) ** 2 + (y[i] - y[i + n - 1]) ** 2 <= 0.0:
                continue
            if count.loc[f].sum() < 2 * n:
                continue
            if not any((int(ff), ped) in close for ff in f):
                continue
            scenes.append({"p": ped, "s": int(f[0]), "e": int(f[-1]), "frames": f})
    for i, sc in enumerate(scenes):
        sc["id"] = i
    return scenes


def _num(v):
    return int(v) if float(v).is_integer() else float(v)


def write_files(df: pd.DataFrame, test_path, private_path, *, fps=2.5, stride: int = 2, frame_scale=1):
    """Write the two files; returns the scenes. ``frame_scale`` divides the frame numbers (10:
    ETH's step of 10 becomes TrajNet++'s step of 1, as in its synthetic files)."""
    df = df.assign(frame=df["frame"] // frame_scale)
    scenes = cut_scenes(df, stride=stride)
    seen = set(int(f) for sc in scenes for f in sc["frames"][:OBS])
    every = set(int(f) for sc in scenes for f in sc["frames"])
    rows = df.sort_values(["frame", "agent_id"], kind="stable")
    for path, frames, tag in ((test_path, seen, lambda sc: 0), (private_path, every, lambda sc: [1 + sc["id"] % 4, []])):
        with open(path, "w") as fh:
            for sc in scenes:
                fh.write(json.dumps({"scene": {"id": sc["id"], "p": _num(sc["p"]), "s": sc["s"], "e": sc["e"],
                                               "fps": fps, "tag": tag(sc)}}) + "\n")
            for r in rows[rows["frame"].isin(frames)].itertuples(index=False):
                fh.write(json.dumps({"track": {"f": int(r.frame), "p": _num(r.agent_id), "x": round(r.x, 2),
                                               "y": round(r.y, 2)}}) + "\n")
    return scenes
