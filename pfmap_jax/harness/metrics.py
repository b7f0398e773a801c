"""Displacement metrics (host- or device-side arrays; plain NumPy here)."""
from __future__ import annotations

import numpy as np

SUCCESS_RADIUS = 0.8  # metres, the GLMP table's threshold
SUCCESS_STEP = 3  # 1-based step: 3 x 0.4 s = 1.2 s, the nearest to GLMP's 1 s


def errors(pred, truth):
    """Per-step Euclidean error [B, p] between pred [B, p, 2] and truth [B, p, 2]."""
    return np.linalg.norm(np.asarray(pred, float) - np.asarray(truth, float), axis=-1)


def summarize(pred, truth) -> dict:
    """ADE, FDE and GLMP success rates (fraction of samples whose error at step 3 = 1.2 s,
    and at the final step, is under 0.8 m) for one set of samples."""
    e = errors(pred, truth)
    n = e.shape[0]
    if n == 0:
        return {"n": 0, "ade": np.nan, "fde": np.nan, "success_1_2s": np.nan, "success_final": np.nan}
    step = min(SUCCESS_STEP, e.shape[1]) - 1
    return {
        "n": int(n),
        "ade": float(e.mean()),
        "fde": float(e[:, -1].mean()),
        "success_1_2s": float((e[:, step] < SUCCESS_RADIUS).mean()),
        "success_final": float((e[:, -1] < SUCCESS_RADIUS).mean()),
    }
