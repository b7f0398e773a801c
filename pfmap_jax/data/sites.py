"""Sites of the bundled data: which sequences share a camera (``eth_ucy/sites.json``), and the
memory files a scene's windows may learn the site from.

* Test windows of benchmark scene S: the **training** files of S's split that belong to the
  site of S's test sequences (zara1: crowds_zara02/03's training parts; univ: uni_examples'
  training part; eth and hotel: none, their site has no other recording).
* Validation windows of S (``part="val"``): per validation file, the training files of S's
  split of the same site **less the file's own recording** (leave one file out: zara1's
  crowds_zara02 validation windows learn from crowds_zara03's training part only).

Nothing here reads a test file's positions: the names come from ``splits.json``.
"""
from __future__ import annotations

import functools
import json
from pathlib import Path

from pfmap_jax.data.readers import data_root, file_stem, split_files
from pfmap_jax.errors import DataError


@functools.lru_cache(maxsize=1)
def sites() -> dict[str, tuple[str, ...]]:
    """Site name -> the sequence stems recorded there."""
    raw = json.loads((data_root() / "sites.json").read_text())["sites"]
    return {k: tuple(v) for k, v in raw.items()}


def site_of(stem: str) -> str | None:
    """The site of a bundled sequence stem (``crowds_zara02`` -> ``zara``), None if unknown."""
    for name, stems in sites().items():
        if stem in stems:
            return name
    return None


def memory_files(scene: str, part: str = "test") -> dict[str, list[Path]]:
    """{sequence stem of each ``part`` file of ``scene``: the memory files of its windows}.

    ``part="test"``: the training files of the scene's split at the site of each test file;
    ``"val"``: the same less the validation file's own recording (leave one file out)."""
    if part not in ("test", "val"):
        raise DataError(f"memory is built for test or val windows, not {part!r}")
    train = split_files(scene, "train")
    out = {}
    for path in split_files(scene, part):
        stem = file_stem(path)
        site = site_of(stem)
        out[stem] = [t for t in train if site is not None and site_of(file_stem(t)) == site
                     and (part == "test" or file_stem(t) != stem)]
    return out
