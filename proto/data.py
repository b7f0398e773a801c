"""Host-side fixture for the proto kernels: every scene's test queries with their matched
candidates, for the pfmap and pfmap_plus configurations, cached under proto/.cache.

``load(scene, method)`` -> dict with ``q`` (query_arrays fields, NumPy), ``cand`` [B, k, p, 2]
float32, ``cand_mask`` [B, k] bool, ``params`` (MapParams), ``cfg`` (ModelConfig).
"""
from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np

CACHE = Path(__file__).resolve().parent / ".cache"
SCENES = ("eth", "hotel", "univ", "zara1", "zara2")
METHODS = ("pfmap", "pfmap_plus")


def _build(scene: str, method: str) -> dict:
    import dataclasses

    from pfmap_jax.evaluate import scene_batch
    from pfmap_jax.methods import Context
    from pfmap_jax.methods_pfmap import PLUS_OPTIONS, model_from_context
    from pfmap_jax.model import query_arrays
    from pfmap_jax.windows import WindowConfig

    window = WindowConfig(pred_len=12)
    batch = scene_batch(scene, "test", window)
    opts = PLUS_OPTIONS if method == "pfmap_plus" else ()
    model = model_from_context(Context(window=window, scene=scene, options=opts))
    cand, cand_mask, _ = model.candidates(batch)
    q = {k: np.asarray(v) for k, v in query_arrays(batch).items()}
    return {"q": q, "cand": np.asarray(cand, np.float32), "cand_mask": np.asarray(cand_mask),
            "params": model.params, "cfg": model.cfg}


def load(scene: str, method: str = "pfmap") -> dict:
    CACHE.mkdir(exist_ok=True)
    path = CACHE / f"{scene}_{method}.pkl"
    if path.is_file():
        with open(path, "rb") as fh:
            return pickle.load(fh)
    d = _build(scene, method)
    import jax
    d["params"] = jax.tree.map(np.asarray, d["params"])
    with open(path, "wb") as fh:
        pickle.dump(d, fh)
    return d


def tile(d: dict, n: int) -> dict:
    """The first n queries of a fixture, repeating it when it is smaller (as bench.py)."""
    B = d["cand"].shape[0]
    idx = np.arange(n) % B
    return {**d, "q": {k: v[idx] for k, v in d["q"].items()}, "cand": d["cand"][idx],
            "cand_mask": d["cand_mask"][idx]}


if __name__ == "__main__":
    for s in SCENES:
        for m in METHODS:
            d = load(s, m)
            print(s, m, d["cand"].shape[0])
