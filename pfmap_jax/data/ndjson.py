"""TrajNet++ ndjson rows: ``{"scene": {...}}`` or ``{"track": {...}}``, one a line. Host-side.

``ndjson_rows`` parses a file in one ``json.loads`` (line by line only to name a bad line) and
checks row shapes; values are checked by ``parsing.validate`` with ``json_num``."""
from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd

from pfmap_jax.errors import DataError

def json_show(v) -> str:
    try:
        return json.dumps(v)
    except (TypeError, ValueError):
        return repr(v)


def json_kind(v) -> str:
    return "NaN" if isinstance(v, float) and math.isnan(v) else "non-numeric"


def json_num(values) -> np.ndarray:
    """JSON numbers -> float64, NaN for anything else (strings, null, booleans, lists)."""
    col = pd.Series(values, dtype=None if values else np.float64)
    if col.dtype.kind in "if":  # all numbers (None would be NaN here: the NaN check names it)
        return col.to_numpy(np.float64)
    ok = np.fromiter((type(v) in (int, float) for v in values), bool, len(values))
    out = np.full(len(values), np.nan)
    if ok.any():
        out[ok] = np.array([v for v, o in zip(values, ok) if o], dtype=np.float64)
    return out


_SCENE_KEYS = ("id", "p", "s", "e")
_TRACK_KEYS = ("f", "p", "x", "y")


def _json_lines(path, lines):
    """(line numbers, objects) of the non-blank lines; one parse of them all, line by line only
    to name the first line that is not JSON."""
    idx = [n for n, ln in enumerate(lines, start=1) if ln and not ln.isspace()]
    try:
        objs = json.loads("[" + ",".join(lines[n - 1] for n in idx) + "]")
        if len(objs) == len(idx):
            return idx, objs
    except ValueError:
        pass
    for n in idx:
        try:
            json.loads(lines[n - 1])
        except ValueError as err:
            msg = getattr(err, "msg", str(err))
            raise DataError(
                f"{path}:{n}: not a JSON row ({msg}); expected {{\"scene\": {{...}}}} or {{\"track\": {{...}}}}"
            ) from None
    raise AssertionError("unreachable: every line parsed alone")  # pragma: no cover


def ndjson_rows(path, text, *, predictions: bool):
    """Parse every line: (lines, scenes, track dicts, their line numbers)."""
    lines = text.splitlines()
    idx, objs = _json_lines(path, lines)
    scenes, tracks, t_lines = [], [], []
    seen_ids = {}
    for n, obj in zip(idx, objs):
        row = obj.get("track") if type(obj) is dict and len(obj) == 1 else None
        if type(row) is dict:  # the common case, checked inline
            if "f" in row and "p" in row and "x" in row and "y" in row and (
                    ("prediction_number" in row or "pred_number" in row) == predictions):
                tracks.append(row)
                t_lines.append(n)
                continue
        kinds = [k for k in ("scene", "track") if isinstance(obj, dict) and k in obj]
        if len(kinds) != 1 or not isinstance(obj[kinds[0]], dict):
            raise DataError(f"{path}:{n}: expected one {{\"scene\": {{...}}}} or {{\"track\": {{...}}}} object per line")
        row = obj[kinds[0]]
        if kinds[0] == "scene":
            missing = [k for k in _SCENE_KEYS if k not in row]
            if missing:
                raise DataError(f"{path}:{n}: scene row without {', '.join(missing)} (expected keys id, p, s, e, fps, tag)")
            for k in _SCENE_KEYS:
                if type(row[k]) not in (int, float) or not math.isfinite(row[k]):
                    raise DataError(f"{path}:{n}: scene {k} must be a number, got {json_show(row[k])}")
            fps = row.get("fps")
            if fps is not None and (type(fps) not in (int, float) or not math.isfinite(fps) or fps <= 0):
                raise DataError(f"{path}:{n}: scene fps must be a positive number of samples per second, got {json_show(fps)}")
            if row["id"] in seen_ids:
                raise DataError(f"{path}:{n}: duplicate scene id {row['id']:g} (first on line {seen_ids[row['id']]})")
            seen_ids[row["id"]] = n
            scenes.append({"id": row["id"], "p": row["p"], "s": row["s"], "e": row["e"],
                           "fps": fps, "tag": row.get("tag"), "line": n})
            continue
        missing = [k for k in _TRACK_KEYS if k not in row]
        if missing:
            raise DataError(f"{path}:{n}: track row without {', '.join(missing)} (expected keys f, p, x, y)")
        is_pred = "prediction_number" in row or "pred_number" in row
        if is_pred and not predictions:
            raise DataError(
                f"{path}:{n}: a prediction row (it has prediction_number); this is a predictions file: "
                f"score it with --pred, not as tracks"
            )
        if predictions and not is_pred:
            raise DataError(
                f"{path}:{n}: track row without prediction_number in a predictions file "
                f"(TrajNet++ prediction rows carry prediction_number and scene_id)"
            )
        tracks.append(row)
        t_lines.append(n)
    return lines, scenes, tracks, np.array(t_lines, dtype=np.int64)

