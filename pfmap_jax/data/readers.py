"""Host-side file readers: trajectory files, obstacle maps, the bundled ETH/UCY data and splits.

Everything here is NumPy/pandas and never runs under ``jax.jit``. Every problem with an
input file raises ``DataError`` with a one-line message naming the file (and the line,
where one is to blame); the CLI turns it into exit status 2 without a traceback.
"""
from __future__ import annotations

import io as _io
import json
import xml.etree.ElementTree as ET
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from pfmap_jax.errors import DataError

COLUMNS = ("frame", "agent_id", "x", "y")
SCENES = ("eth", "hotel", "univ", "zara1", "zara2")


def data_root() -> Path:
    """Folder of the bundled ETH/UCY copy (package data; ``../shared`` is never read)."""
    return Path(str(resources.files("pfmap_jax") / "data" / "eth_ucy"))


def read_trajectories(path) -> pd.DataFrame:
    """Read a 4-column ``frame agent_id x y`` whitespace-separated file.

    Returns a DataFrame with columns frame (int64), agent_id (float64), x, y (float64),
    sorted by (frame, agent_id). Raises ``DataError`` for a missing or empty file, a line
    with the wrong number of fields, a non-numeric field, NaN/inf, or a duplicate
    (frame, agent) row.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such file")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise DataError(f"{path}: cannot read ({err.__class__.__name__})") from None
    lines = text.splitlines()
    numbered = [(n, ln) for n, ln in enumerate(lines, start=1) if ln.strip()]
    if not numbered:
        raise DataError(f"{path}: empty file (expected lines 'frame agent_id x y')")
    for n, ln in numbered:
        if len(ln.split()) != 4:
            raise DataError(
                f"{path}:{n}: expected 4 fields 'frame agent_id x y', got {len(ln.split())}"
            )
    raw = pd.read_csv(
        _io.StringIO("\n".join(ln for _, ln in numbered)),
        sep=r"\s+",
        header=None,
        names=list(COLUMNS),
        dtype=str,
        keep_default_na=False,
    )
    line_no = np.array([n for n, _ in numbered])
    df = pd.DataFrame({c: pd.to_numeric(raw[c], errors="coerce") for c in COLUMNS})
    bad = df.isna().any(axis=1).to_numpy()
    if bad.any():
        r = int(np.argmax(bad))
        col = next(c for c in COLUMNS if pd.isna(df[c].iloc[r]))
        val = raw[col].iloc[r]
        kind = "NaN" if val.lower() == "nan" else "non-numeric"
        raise DataError(f"{path}:{line_no[r]}: {kind} value {val!r} in column {col}")
    vals = df.to_numpy()
    inf = ~np.isfinite(vals).all(axis=1)
    if inf.any():
        r = int(np.argmax(inf))
        raise DataError(f"{path}:{line_no[r]}: infinite value in line {lines[line_no[r] - 1].strip()!r}")
    frac = df["frame"].to_numpy() % 1 != 0
    if frac.any():
        r = int(np.argmax(frac))
        raise DataError(f"{path}:{line_no[r]}: frame number {raw['frame'].iloc[r]!r} is not an integer")
    df["frame"] = df["frame"].astype(np.int64)
    dup = df.duplicated(subset=["frame", "agent_id"]).to_numpy()
    if dup.any():
        r = int(np.argmax(dup))
        raise DataError(
            f"{path}:{line_no[r]}: duplicate row for frame {df['frame'].iloc[r]} "
            f"agent {df['agent_id'].iloc[r]:g}"
        )
    return df.sort_values(["frame", "agent_id"], kind="stable").reset_index(drop=True)


def read_obstacles(path) -> tuple[np.ndarray, np.ndarray]:
    """Parse an OpenTraj ``map.xml``: (segments [S, 4] x1 y1 x2 y2, circles [C, 3] x y r)."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such obstacle file")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as err:
        raise DataError(f"{path}: not valid XML ({err})") from None
    segs, circs = [], []
    try:
        for el in root.iter():
            tag = el.tag.rsplit("}", 1)[-1]
            if tag == "Line":
                segs.append([float(el.attrib[k]) for k in ("x1", "y1", "x2", "y2")])
            elif tag == "Circle":
                circs.append([float(el.attrib[k]) for k in ("x", "y", "radius")])
    except (KeyError, ValueError) as err:
        raise DataError(f"{path}: malformed obstacle element ({err})") from None
    segs = np.asarray(segs, dtype=np.float64).reshape(-1, 4)
    circs = np.asarray(circs, dtype=np.float64).reshape(-1, 3)
    if not (np.isfinite(segs).all() and np.isfinite(circs).all()):
        raise DataError(f"{path}: non-finite obstacle coordinate")
    return segs, circs


def bundled_obstacles(stem: str):
    """Obstacles of a bundled sequence (``biwi_eth``...), or empty arrays where none exist."""
    p = data_root() / "obstacles" / f"{stem}.map.xml"
    if p.is_file():
        return read_obstacles(p)
    return np.zeros((0, 4)), np.zeros((0, 3))


def split_files(scene: str, part: str) -> list[Path]:
    """Files of the standard leave-one-out split: part in {'train', 'val', 'test'}."""
    if scene not in SCENES:
        raise DataError(f"unknown scene {scene!r}; choose from {', '.join(SCENES)}")
    splits = json.loads((data_root() / "splits.json").read_text())["splits"]
    return [data_root() / rel for rel in splits[scene][part]]


def file_stem(path) -> str:
    """Sequence name of a data file: ``train/biwi_eth_train.txt`` -> ``biwi_eth``."""
    stem = Path(path).stem
    for suffix in ("_train", "_val"):
        if stem.endswith(suffix):
            return stem[: -len(suffix)]
    return stem
