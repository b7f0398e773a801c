"""Grand Central Station as 2.5 Hz windows: the cross-site check, never in a split or selection.

The shipped 1.25 Hz file is resampled inside each track to 0.4 s (midpoints, never
extrapolated), tracks with a gap or a step over ``MAX_STEP_M`` dropped, frames numbered in
2.5 Hz steps. ``grand_central_batch`` windows every ``every``-th block of ``block`` steps and
thins the samples to at most ``max_samples``. No obstacle map."""
from __future__ import annotations

import gzip
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from pfmap_jax.data.windows import WindowConfig, concat, windows_from_frame
from pfmap_jax.errors import DataError
from pfmap_jax.types import Batch

MAX_STEP_M = 1.6  # metres per 0.4 s step
SOURCE_STEP = 20  # video frames between annotations (1.25 Hz at 25 fps)


def gc_file() -> Path:
    return Path(str(resources.files("pfmap_jax") / "data" / "gc" / "grand_central.txt.gz"))


def resample_tracks(df: pd.DataFrame, step: int = SOURCE_STEP, max_step: float = MAX_STEP_M) -> pd.DataFrame:
    """Each agent's track at twice its rate (midpoints interpolated), frames renumbered as
    ``frame // (step // 2)``; tracks with a gap or a step over ``max_step`` dropped."""
    out = []
    half = step // 2
    for aid, g in df.groupby("agent_id", sort=False):
        g = g.sort_values("frame")
        fr = g["frame"].to_numpy()
        if len(fr) < 2 or np.any(np.diff(fr) != step):
            continue
        t = np.arange(fr[0], fr[-1] + 1, half)
        x = np.interp(t, fr, g["x"].to_numpy())
        y = np.interp(t, fr, g["y"].to_numpy())
        if np.hypot(np.diff(x), np.diff(y)).max() > max_step:
            continue
        out.append(pd.DataFrame({"frame": t // half, "agent_id": float(aid), "x": x, "y": y}))
    if not out:
        raise DataError("no track of at least two annotations to resample")
    return pd.concat(out, ignore_index=True).sort_values(["frame", "agent_id"]).reset_index(drop=True)


def grand_central_tracks() -> pd.DataFrame:
    """The shipped Grand Central annotations at 2.5 Hz (``frame agent_id x y``)."""
    with gzip.open(gc_file(), "rt") as fh:
        df = pd.read_csv(fh, sep=r"\s+", header=None, names=["frame", "agent_id", "x", "y"])
    return resample_tracks(df)


def grand_central_batch(window: WindowConfig, *, max_samples: int = 3000, block: int = 500,
                        every: int = 4, tracks: pd.DataFrame | None = None) -> Batch:
    """Windows of Grand Central under ``window`` (see the module docstring)."""
    df = grand_central_tracks() if tracks is None else tracks
    parts = []
    for k in range(0, int(df["frame"].max()) // block + 1, every):
        part = df[(df["frame"] >= k * block) & (df["frame"] < (k + 1) * block)]
        if len(part):
            parts.append(windows_from_frame(part, window, name="grand_central"))
    b = concat(parts)
    return b.take(np.arange(0, b.size, -(-b.size // max_samples)))
