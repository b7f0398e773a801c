"""The guard against predicting on bundled data: which bundled sequences a table's tracks come
from, by content. Host-side NumPy/pandas.

``bundled_overlap`` names the bundled sequences whose tracks are in a table: positions rounded
to 1 cm (TrajNet++'s own rounding) are hash-joined with each bundled sequence's; an input agent
belongs to a sequence when at least 8 of its distinct positions (an observation window's
worth) and at least 20% of them are that sequence's. Frame numbers, agent ids and row order
play no part. Measured over the 56 ordered pairs of different bundled sequences, no agent of
one shares more than 7 distinct positions with another, and none sharing 4 or more shares over
5.3% of its own; a copy of a bundled sequence shares 100% at 2.5 Hz, 50% once resampled from
1.25 Hz, 25% at 10 Hz (100% resampled).
"""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pandas as pd

from pfmap_jax.data.parsing import COLUMNS
from pfmap_jax.data.readers import data_root


OVERLAP_RESOLUTION = 0.01  # metres: positions compared on a 1 cm grid (TrajNet++ rounds to 2 decimals)
OVERLAP_MIN_POSITIONS = 8  # an agent counts with at least this many distinct positions found ...
OVERLAP_MIN_FRACTION = 0.2  # ... that are at least this fraction of its distinct positions


def _position_keys(x, y) -> tuple[np.ndarray, np.ndarray]:
    """(keys, ok): one int64 per position on the 1 cm grid; ok False for coordinates off the key range."""
    xi = np.rint(np.asarray(x, np.float64) / OVERLAP_RESOLUTION)
    yi = np.rint(np.asarray(y, np.float64) / OVERLAP_RESOLUTION)
    ok = np.isfinite(xi) & np.isfinite(yi) & (np.abs(xi) < 2**30) & (np.abs(yi) < 2**30)
    xi = np.where(ok, xi, 0).astype(np.int64) + 2**30
    yi = np.where(ok, yi, 0).astype(np.int64) + 2**30
    return (xi << 32) | yi, ok


@functools.lru_cache(maxsize=4)
def _bundled_keys(root: str) -> tuple[tuple[str, ...], pd.DataFrame]:
    """Stems of ``all/*.txt`` and a frame (key, stem index) of their distinct positions."""
    stems, parts = [], []
    for i, p in enumerate(sorted(Path(root, "all").glob("*.txt"))):
        df = pd.read_csv(p, sep=r"\s+", header=None, names=list(COLUMNS), usecols=[2, 3])
        keys, ok = _position_keys(df["x"].to_numpy(), df["y"].to_numpy())
        stems.append(p.stem)
        parts.append(pd.DataFrame({"key": np.unique(keys[ok]), "stem": i}))
    table = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame({"key": [], "stem": []})
    return tuple(stems), table


def overlap_counts(table: pd.DataFrame, *, root=None) -> pd.DataFrame:
    """Per bundled sequence with any matching agent: stem, agents (input agents matched to it),
    rows (the input rows of those agents) and fraction (rows / input rows), most rows first.

    An input agent matches a bundled sequence when at least ``OVERLAP_MIN_POSITIONS`` of its
    distinct positions, and at least ``OVERLAP_MIN_FRACTION`` of them, rounded to 1 cm, are
    positions of that sequence. Frame numbers and agent ids play no part (renumbered or
    relabelled copies match), nor does the row order (any subset matches, a train or val part
    too). A hash join over distinct positions: linear in the input.
    """
    stems, ref = _bundled_keys(str(root or data_root()))
    keys, ok = _position_keys(table["x"].to_numpy(), table["y"].to_numpy())
    agents = table["agent_id"].to_numpy()
    pos = pd.DataFrame({"agent": agents[ok], "key": keys[ok]}).drop_duplicates()
    n_pos = pos.groupby("agent").size()
    hits = pos.merge(ref, on="key", how="inner").groupby(["agent", "stem"]).size().rename("hits").reset_index()
    hits["n"] = n_pos.reindex(hits["agent"]).to_numpy()
    hit = hits[(hits["hits"] >= OVERLAP_MIN_POSITIONS) & (hits["hits"] >= OVERLAP_MIN_FRACTION * hits["n"])]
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


def bundled_overlap(table: pd.DataFrame, *, root=None) -> list[str]:
    """Stems of the bundled ETH/UCY sequences (``all/*.txt``, e.g. ``students003``) whose tracks
    appear in ``table``, detected by content (``overlap_counts``), sorted by name.

    Pass the table the matcher sees (``to_model_rate``'s): a copy of a bundled sequence at
    another rate shares only some of its positions with it at the file's own rate.
    """
    return sorted(overlap_counts(table, root=root)["stem"])
