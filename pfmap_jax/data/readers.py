"""Host-side readers: trajectory files, obstacle maps, the bundled ETH/UCY data and its splits.
Problems raise a one-line ``DataError`` naming the file (the CLI's exit status 2)."""
from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from pfmap_jax.data.parsing import parse_text, read_text
from pfmap_jax.errors import DataError

SCENES = ("eth", "hotel", "univ", "zara1", "zara2")


def data_root() -> Path:
    """Folder of the bundled ETH/UCY copy (package data: nothing outside the package is read)."""
    return Path(str(resources.files("pfmap_jax") / "data" / "eth_ucy"))


def read_trajectories(path) -> pd.DataFrame:
    """A 4-column ``frame agent_id x y`` file -> DataFrame sorted by (frame, agent_id), with
    ``parsing.parse_text``'s checks."""
    path = Path(path)
    df, _, _ = parse_text(path, read_text(path))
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


def bundled_map(stem: str) -> Path | None:
    """The obstacle map file of a bundled sequence (``biwi_eth``...), or None where it has none."""
    p = data_root() / "obstacles" / f"{stem}.map.xml"
    return p if p.is_file() else None


def bundled_obstacles(stem: str):
    """Obstacles of a bundled sequence (``biwi_eth``...), or empty arrays where none exist."""
    p = bundled_map(stem)
    if p is not None:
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
