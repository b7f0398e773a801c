"""Writers of track and prediction files (TrajNet++ ndjson and our CSV). Host-side.

``write_ndjson`` writes observed tracks with exact positions (a round trip gives the same
table); ``write_predictions_ndjson`` writes TrajNet++ prediction rows with
``prediction_number`` and ``scene_id``, one scene row per predicted sample, as TrajNet++'s own
writer does; ``write_predictions_csv`` writes ``agent_id, start_frame, [sample,] frame, step,
x, y``. ``predictions.read_predictions`` reads either back for scoring. A ``.gz`` name is
compressed.
"""
from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pandas as pd

from pfmap_jax.data.formats import Tracks
from pfmap_jax.data.parsing import whole
from pfmap_jax.data.rates import DEFAULT_FPS, check_fps
from pfmap_jax.errors import DataError


def open_write(path):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".gz":
        return gzip.open(path, "wt")
    return open(path, "w")


def _num_str(values) -> pd.Series:
    """Numbers as JSON/CSV text: whole numbers without a decimal point, others exactly (repr)."""
    v = np.asarray(values)
    if v.dtype.kind in "iu":
        return pd.Series(v).astype(str)
    v = v.astype(np.float64)
    if np.all(v % 1 == 0) and np.all(np.abs(v) < 2**53):
        return pd.Series(v.astype(np.int64)).astype(str)
    return pd.Series(v).astype(str)


def _track_lines(frame, agent, x, y, extra_cols=()) -> pd.Series:
    s = ('{"track": {"f": ' + _num_str(frame) + ', "p": ' + _num_str(agent)
         + ', "x": ' + pd.Series(np.asarray(x, np.float64)).astype(str)
         + ', "y": ' + pd.Series(np.asarray(y, np.float64)).astype(str))
    for name, col in extra_cols:
        s = s + f', "{name}": ' + _num_str(col)
    return s + "}}"


def _json_value(v):
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.floating, float)):
        return int(v) if float(v).is_integer() else float(v)
    return v


def write_ndjson(path, tracks, *, fps=None, scenes=None) -> int:
    """Write observed tracks as TrajNet++ ndjson; returns the number of track rows.

    ``tracks`` is a ``Tracks`` or a DataFrame (frame, agent_id, x, y). ``fps`` defaults to the
    Tracks' rate (2.5 for a DataFrame). ``scenes`` is a list of dicts id, p, s, e (fps, tag
    optional); by default a Tracks' own ndjson scenes, else one scene per agent spanning its
    track (id 0.., tag 0, TrajNet++'s value for an uncategorised scene). Scene rows come first
    and carry ``fps``. Positions are written exactly (shortest round-trip repr), so reading the
    file back gives the same table. A ``.gz`` name is compressed.
    """
    if isinstance(tracks, Tracks):
        table = tracks.table
        fps = tracks.fps if fps is None else fps
        if scenes is None and tracks.scenes:
            scenes = tracks.scenes
    else:
        table = tracks
    fps = DEFAULT_FPS if fps is None else check_fps(fps)
    table = table.sort_values(["frame", "agent_id"], kind="stable")
    if scenes is None:
        g = table.groupby("agent_id", sort=True)["frame"]
        span = pd.DataFrame({"s": g.min(), "e": g.max()}).reset_index()
        scenes = [{"id": i, "p": p, "s": s, "e": e, "tag": 0}
                  for i, (p, s, e) in enumerate(span[["agent_id", "s", "e"]].itertuples(index=False))]
    scene_lines = [
        json.dumps({"scene": {"id": _json_value(sc["id"]), "p": _json_value(sc["p"]), "s": _json_value(sc["s"]),
                              "e": _json_value(sc["e"]), "fps": _json_value(fps), "tag": _json_value(sc.get("tag", 0))}})
        for sc in scenes
    ]
    lines = _track_lines(table["frame"].to_numpy(), table["agent_id"].to_numpy(),
                         table["x"].to_numpy(), table["y"].to_numpy())
    with open_write(path) as fh:
        if scene_lines:
            fh.write("\n".join(scene_lines) + "\n")
        fh.write("\n".join(lines) + "\n")
    return len(table)


def _pred_arrays(pred, agent_id, start_frame, last_frame, frame_step):
    """Shapes: pred [B, p, 2] or [B, k, p, 2]; agent_id, start_frame, last_frame [B]; frame_step scalar.

    Returns flat arrays in (b, sample, step) order and k.
    """
    pred = np.asarray(pred, dtype=np.float64)
    if pred.ndim == 3:
        pred = pred[:, None]
    if pred.ndim != 4 or pred.shape[-1] != 2:
        raise ValueError(f"pred must be [B, p, 2] or [B, k, p, 2], got shape {pred.shape}")
    B, k, p, _ = pred.shape
    agent_id = np.asarray(agent_id, np.float64).reshape(-1)
    start_frame = np.asarray(start_frame).reshape(-1)
    last_frame = np.asarray(last_frame).reshape(-1)
    for name, arr in (("agent_id", agent_id), ("start_frame", start_frame), ("last_frame", last_frame)):
        if arr.shape != (B,):
            raise ValueError(f"{name} must have shape [{B}], got {arr.shape}")
    if not np.isfinite(pred).all():
        raise DataError("a prediction is not finite (NaN or infinity); nothing written")
    step = np.tile(np.arange(1, p + 1), B * k)
    b = np.repeat(np.arange(B), k * p)
    sample = np.tile(np.repeat(np.arange(k), p), B)
    frame = whole(last_frame[b] + step * frame_step)
    return dict(b=b, sample=sample, step=step, frame=frame, agent_id=agent_id[b],
                start_frame=whole(start_frame[b]), x=pred[..., 0].ravel(), y=pred[..., 1].ravel(), k=k, p=p, B=B)


def write_predictions_csv(path, pred, agent_id, start_frame, last_frame, frame_step, *, float_format="%.4f") -> int:
    """Write predictions as our CSV; returns the number of rows.

    pred [B, p, 2] (world metres) or [B, k, p, 2] (k samples); agent_id [B]; start_frame [B]
    (first observed frame) and last_frame [B] (last observed frame), both in the file's own
    numbering (``RateInfo.file_frame``); frame_step: file frames per prediction step
    (``RateInfo.model_step``). Step j (1..p) is at frame ``last_frame + j * frame_step``.
    Columns: agent_id, start_frame, [sample 0..k-1 when k > 1], frame, step, x, y.
    """
    d = _pred_arrays(pred, agent_id, start_frame, last_frame, frame_step)
    cols = {"agent_id": whole(d["agent_id"]), "start_frame": d["start_frame"]}
    if d["k"] > 1:
        cols["sample"] = d["sample"]
    cols.update(frame=d["frame"], step=d["step"], x=d["x"], y=d["y"])
    table = pd.DataFrame(cols)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    table.to_csv(path, index=False, float_format=float_format)
    return len(table)


def write_predictions_ndjson(path, pred, agent_id, start_frame, last_frame, frame_step, *, scene_id=None,
                             fps=DEFAULT_FPS) -> int:
    """Write predictions as TrajNet++ ndjson; returns the number of track rows.

    Arguments as ``write_predictions_csv``; ``scene_id`` [B] defaults to 0..B-1. Each sample b
    gets a scene row (id, p = its agent, s = start_frame, e = its last predicted frame, fps,
    tag 0, as TrajNet++'s own prediction writer does), then track rows f, p, x, y,
    prediction_number (0..k-1) and scene_id, frames continuing the observed spacing.
    """
    d = _pred_arrays(pred, agent_id, start_frame, last_frame, frame_step)
    fps = check_fps(fps)
    B, k, p = d["B"], d["k"], d["p"]
    sid = np.arange(B) if scene_id is None else np.asarray(scene_id).reshape(-1)
    if sid.shape != (B,):
        raise ValueError(f"scene_id must have shape [{B}], got {sid.shape}")
    last = d["frame"].reshape(B, k * p)[:, -1]
    sc = ('{"scene": {"id": ' + _num_str(sid) + ', "p": ' + _num_str(np.asarray(agent_id, np.float64).reshape(-1))
          + ', "s": ' + _num_str(whole(np.asarray(start_frame).reshape(-1))) + ', "e": ' + _num_str(last)
          + f', "fps": {_json_value(fps)}, "tag": 0}}}}')
    tr = _track_lines(d["frame"], d["agent_id"], d["x"], d["y"],
                      extra_cols=(("prediction_number", d["sample"]), ("scene_id", sid[d["b"]])))
    # each scene row followed by its tracks
    order = np.argsort(np.r_[np.arange(B) * (k * p + 1), np.arange(B * k * p) + d["b"] + 1], kind="stable")
    lines = pd.concat([sc, tr], ignore_index=True).to_numpy()[order]
    with open_write(path) as fh:
        fh.write("\n".join(lines) + "\n")
    return B * k * p

