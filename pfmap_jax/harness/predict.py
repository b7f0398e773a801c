"""``pfmap predict``: predictions for a user's own track file. Host-side."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from pfmap_jax.data.readers import read_obstacles, read_trajectories
from pfmap_jax.data.windows import WindowConfig, windows_from_frame
from pfmap_jax.errors import DataError
from pfmap_jax.methods import Context, make as make_method


def predict_file(path, out, *, horizon=12, method="cvm", obstacles=None, params=None, options=()):
    """Predict every f-frame window of ``path``; write ``out`` CSV. Returns (rows, notes).

    The database of data-driven methods is all the bundled training data (``scene=None``).
    """
    df = read_trajectories(path)
    window = WindowConfig(pred_len=horizon)
    obs = read_obstacles(obstacles) if obstacles else None
    batch = windows_from_frame(df, window, name=Path(path).stem, obstacles=obs, future=False)
    predictor = make_method(method, Context(window=window, scene=None, params=params, options=options))
    forecast = predictor.predict(batch)
    pred = forecast.world  # [B, p, 2]
    if not np.isfinite(pred).all():
        raise DataError(f"{path}: method {method} produced a non-finite prediction")
    B, p = pred.shape[:2]
    table = pd.DataFrame(
        {
            "agent_id": np.repeat(batch.agent_id, p),
            "start_frame": np.repeat(batch.start_frame, p),
            "step": np.tile(np.arange(1, p + 1), B),
            "x": pred[..., 0].ravel(),
            "y": pred[..., 1].ravel(),
        }
    )
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    table.to_csv(out, index=False, float_format="%.4f")
    notes = []
    short = batch.obs_steps < window.obs_len
    if short.any():
        ids = ", ".join(f"{a:g}" for a in batch.agent_id[short][:10])
        notes.append(
            f"note: {short.sum()} agent(s) seen in fewer than {window.obs_len} consecutive frames were "
            f"predicted from a front-padded track (one seen once stands still): {ids}"
        )
    if forecast.diagnostics is not None:
        notes += [f"note: {k} = {v}" for k, v in forecast.diagnostics._asdict().items()]
    return B, notes
