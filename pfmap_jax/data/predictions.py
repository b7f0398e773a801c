"""Reading prediction files back for scoring: our CSV or TrajNet++ ndjson -> one table. Host-side."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from pfmap_jax.data.formats import format_of
from pfmap_jax.data.ndjson import json_kind, json_num, json_show, ndjson_rows
from pfmap_jax.data.parsing import PRED_ALIASES, parse_delimited, read_text, validate, whole
from pfmap_jax.errors import DataError


def read_predictions(path, *, fmt=None) -> pd.DataFrame:
    """A predictions file (our CSV or TrajNet++ ndjson) -> DataFrame.

    Columns agent_id, start_frame, sample (0 without a column), step (1..p), frame, x, y; ndjson
    adds scene_id (-1 without one). Frames are int64 when whole, else float64 (NaN: not in the
    file). ndjson: sample = prediction_number, start_frame = the scene row's ``s``, step = the rank
    of the frame within (scene_id, sample, agent). Sorted by agent_id, start_frame, sample, step."""
    path = Path(path)
    kind = format_of(path, fmt)
    text = read_text(path)
    if kind == "ndjson":
        return _read_pred_ndjson(path, text)
    lines, line_no, raw, num, names, _ = parse_delimited(
        path, text, PRED_ALIASES, ("agent_id", "start_frame", "step", "x", "y"), "agent_id, start_frame, step, x, y"
    )
    ints = [c for c in ("start_frame", "sample", "step") if c in num]
    df = validate(path, raw, num, line_no, lines, names=names, ints=(), unique=())
    for c in ints:
        if c == "start_frame":
            continue
        frac = (df[c].to_numpy() % 1 != 0) | (df[c].to_numpy() < (1 if c == "step" else 0))
        if frac.any():
            r = int(np.argmax(frac))
            least = "1" if c == "step" else "0"
            raise DataError(f"{path}:{line_no[r]}: {names[c]} {raw[c][r]!r} is not a whole number >= {least}")
        df[c] = df[c].astype(np.int64)
    if "sample" not in df:
        df["sample"] = np.zeros(len(df), np.int64)
    if "frame" not in df:
        df["frame"] = np.full(len(df), np.nan)
    df["start_frame"] = whole(df["start_frame"].to_numpy())
    df["frame"] = whole(df["frame"].to_numpy()) if not df["frame"].isna().any() else df["frame"]
    dup = df.duplicated(subset=["agent_id", "start_frame", "sample", "step"]).to_numpy()
    if dup.any():
        r = int(np.argmax(dup))
        raise DataError(
            f"{path}:{line_no[r]}: duplicate prediction for agent {df['agent_id'].iloc[r]:g} start_frame "
            f"{df['start_frame'].iloc[r]:g} sample {df['sample'].iloc[r]} step {df['step'].iloc[r]}"
        )
    df = df[["agent_id", "start_frame", "sample", "step", "frame", "x", "y"]]
    return df.sort_values(["agent_id", "start_frame", "sample", "step"], kind="stable").reset_index(drop=True)


def _read_pred_ndjson(path, text):
    lines, scenes, tracks, line_no = ndjson_rows(path, text, predictions=True)
    if not tracks:
        raise DataError(f"{path}: no prediction rows (expected TrajNet++ track rows with prediction_number)")
    keys = {"frame": "f", "agent_id": "p", "x": "x", "y": "y", "sample": "prediction_number", "scene_id": "scene_id"}
    raw = {c: [t.get(k, t.get("pred_number")) if c == "sample" else t.get(k, -1 if c == "scene_id" else None)
               for t in tracks] for c, k in keys.items()}
    num = {c: json_num(v) for c, v in raw.items()}
    df = validate(path, raw, num, line_no, lines, where="field", names=keys, show=json_show, kind=json_kind,
                   ints=("sample", "scene_id"), unique=())
    neg = df["sample"].to_numpy() < 0
    if neg.any():
        r = int(np.argmax(neg))
        raise DataError(f"{path}:{line_no[r]}: prediction_number {df['sample'].iloc[r]} is negative")
    dup = df.duplicated(subset=["scene_id", "sample", "agent_id", "frame"]).to_numpy()
    if dup.any():
        r = int(np.argmax(dup))
        raise DataError(
            f"{path}:{line_no[r]}: duplicate prediction for scene {df['scene_id'].iloc[r]} prediction_number "
            f"{df['sample'].iloc[r]} agent {df['agent_id'].iloc[r]:g} frame {df['frame'].iloc[r]:g}"
        )
    start = {sc["id"]: sc["s"] for sc in scenes}
    df["start_frame"] = whole(df["scene_id"].map(start).astype(np.float64).to_numpy())
    df["frame"] = whole(df["frame"].to_numpy())
    df = df.sort_values(["scene_id", "sample", "agent_id", "frame"], kind="stable")
    df["step"] = df.groupby(["scene_id", "sample", "agent_id"], sort=False).cumcount().to_numpy() + 1
    df = df[["agent_id", "start_frame", "sample", "step", "frame", "x", "y", "scene_id"]]
    return df.sort_values(["agent_id", "start_frame", "sample", "step", "scene_id"], kind="stable").reset_index(drop=True)

