"""Writers of track and prediction files, TrajNet++ ndjson and our CSV (a ``.gz`` name is
compressed). ``PredictionWriter`` streams either chunk by chunk (``pfmap predict``'s writer);
``predictions.read_predictions`` reads them back. Host-side."""
from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pandas as pd

from pfmap_jax.data import textout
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

    ``tracks``: a ``Tracks`` or a DataFrame (frame, agent_id, x, y); ``scenes``: dicts id, p, s, e
    (default: the Tracks' own, else one per agent spanning its track). Positions are exact, so a
    round trip gives the same table."""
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


def _check_pred(pred, agent_id, start_frame, last_frame):
    """pred [B, p, 2] or [B, k, p, 2] -> [B, k, p, 2] float64 and the three [B] arrays, checked."""
    pred = np.asarray(pred, dtype=np.float64)
    if pred.ndim == 3:
        pred = pred[:, None]
    if pred.ndim != 4 or pred.shape[-1] != 2:
        raise ValueError(f"pred must be [B, p, 2] or [B, k, p, 2], got shape {pred.shape}")
    B = pred.shape[0]
    agent_id = np.asarray(agent_id, np.float64).reshape(-1)
    start_frame = np.asarray(start_frame).reshape(-1)
    last_frame = np.asarray(last_frame).reshape(-1)
    for name, arr in (("agent_id", agent_id), ("start_frame", start_frame), ("last_frame", last_frame)):
        if arr.shape != (B,):
            raise ValueError(f"{name} must have shape [{B}], got {arr.shape}")
    if not np.isfinite(pred).all():
        raise DataError("a prediction is not finite (NaN or infinity); nothing written")
    return pred, agent_id, start_frame, last_frame


class PredictionWriter:
    """Predictions streamed to one file, chunk by chunk: our CSV or TrajNet++ ndjson.

    ``fmt`` by name when None (``.ndjson``/``.json``: ndjson); ``decimals``: digits of x and y
    (None: exact); ``k``: samples per window; ``fps``: the ndjson scene rows' rate.
    ``write(...)`` appends a chunk (arguments as ``write_predictions_csv``) and returns its rows."""

    def __init__(self, path, *, fmt=None, k: int = 1, decimals: int | None = 4, fps=DEFAULT_FPS):
        path = Path(path)
        if fmt is None:
            name = path.name.lower().removesuffix(".gz")
            fmt = "ndjson" if name.endswith((".ndjson", ".json")) else "csv"
        if fmt not in ("csv", "ndjson"):
            raise DataError(f"prediction format must be csv or ndjson, got {fmt!r}")
        self.fmt, self.k, self.decimals, self.fps = fmt, int(k), decimals, check_fps(fps)
        self.path, self.rows, self.windows = path, 0, 0
        path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = gzip.open(path, "wb") if path.suffix.lower() == ".gz" else open(path, "wb")
        if fmt == "csv":
            cols = ["agent_id", "start_frame"] + (["sample"] if self.k > 1 else []) + ["frame", "step", "x", "y"]
            self._fh.write((",".join(cols) + "\n").encode())

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        self._fh.close()

    def _xy(self, v):
        return textout.exact(v) if self.decimals is None else textout.fixed(v, self.decimals)

    def write(self, pred, agent_id, start_frame, last_frame, frame_step) -> int:
        pred, agent_id, start_frame, last_frame = _check_pred(pred, agent_id, start_frame, last_frame)
        B, k, p, _ = pred.shape
        if k != self.k:
            raise ValueError(f"pred has {k} samples per window, the writer {self.k}")
        if B == 0:
            return 0
        n = B * k * p
        step = np.tile(np.arange(1, p + 1), B * k)
        b = np.repeat(np.arange(B), k * p)
        sample = np.tile(np.repeat(np.arange(k), p), B)
        frame = whole(last_frame[b] + step * frame_step)
        xy = self._xy(pred.reshape(-1))  # x and y in one pass: [2n, w]
        x, y = xy[0::2], xy[1::2]
        comma = textout.literal(",", n)
        if self.fmt == "csv":
            cols = [textout.number(agent_id)[b], comma, textout.number(start_frame)[b], comma]
            if k > 1:
                cols += [np.tile(np.repeat(textout.integers(np.arange(k)), p, axis=0), (B, 1)), comma]
            steps = np.tile(textout.integers(np.arange(1, p + 1)), (B * k, 1))  # [n, w], formatted once
            cols += [textout.number(frame), comma, steps, comma, x, comma, y]
            self._fh.write(textout.join(cols))
        else:
            sid = self.windows + np.arange(B)
            L = textout.literal
            scene = textout.rows([
                L('{"scene": {"id": ', B), textout.integers(sid), L(', "p": ', B), textout.number(agent_id),
                L(', "s": ', B), textout.number(start_frame), L(', "e": ', B),
                textout.number(frame.reshape(B, k * p)[:, -1]),
                L(f', "fps": {_json_value(self.fps)}, "tag": 0}}}}', B)])
            track = textout.rows([
                L('{"track": {"f": ', n), textout.number(frame), L(', "p": ', n), textout.number(agent_id)[b],
                L(', "x": ', n), x, L(', "y": ', n), y, L(', "prediction_number": ', n), textout.integers(sample),
                L(', "scene_id": ', n), textout.integers(sid)[b], L("}}", n)])
            w = max(scene.shape[1], track.shape[1])
            block = np.concatenate([textout.pad_to(scene, w)[:, None], textout.pad_to(track, w).reshape(B, k * p, w)],
                                   axis=1)  # [B, 1 + k p, w]: each scene row, then its tracks
            self._fh.write(textout.squeeze(block))
        self.rows += n
        self.windows += B
        return n

    def write_scenes(self, rows, pred, agent_id, scene, last_frame, frame_step) -> int:
        """Append whole TrajNet++ scenes' predictions (ndjson only); returns the track rows.

        Args: rows the input's scene dicts, written back; pred [B, k, p, 2]; agent_id [B]; scene [B]
        index into ``rows``; last_frame [B] the scene's last observed frame. Rows are ordered as
        TrajNet++'s own writer orders them."""
        if self.fmt != "ndjson":
            raise DataError("scene predictions are TrajNet++ ndjson rows; the writer is writing CSV")
        pred, agent_id, _, last_frame = _check_pred(pred, agent_id, np.zeros(len(agent_id)), last_frame)
        B, k, p, _ = pred.shape
        if k != self.k:
            raise ValueError(f"pred has {k} samples per window, the writer {self.k}")
        scene = np.asarray(scene, np.int64).reshape(-1)
        if B == 0:
            return 0
        used = np.unique(scene)
        lines = [json.dumps({"scene": {"id": _json_value(rows[i]["id"]), "p": _json_value(rows[i]["p"]),
                                       "s": _json_value(rows[i]["s"]), "e": _json_value(rows[i]["e"]),
                                       "fps": _json_value(rows[i].get("fps") or self.fps),
                                       "tag": rows[i].get("tag") if rows[i].get("tag") is not None else 0}})
                 for i in used]
        b, m, j = (a.reshape(-1) for a in np.meshgrid(np.arange(B), np.arange(k), np.arange(p), indexing="ij"))
        n = len(b)
        ids = np.array([rows[i]["id"] for i in scene], np.float64)
        L = textout.literal
        xy = self._xy(pred.reshape(-1))
        frame = whole(last_frame[b] + (j + 1) * frame_step)
        track = textout.rows([
            L('{"track": {"f": ', n), textout.number(frame), L(', "p": ', n), textout.number(agent_id)[b],
            L(', "x": ', n), xy[0::2], L(', "y": ', n), xy[1::2], L(', "prediction_number": ', n),
            textout.integers(m), L(', "scene_id": ', n), textout.number(ids)[b], L("}}", n)])
        head = textout.strings([ln + "\n" for ln in lines])
        w = max(track.shape[1], head.shape[1])
        block = np.concatenate([textout.pad_to(head, w), textout.pad_to(track, w)])
        # each scene's row, then its tracks by prediction number, window, step
        key_scene = np.concatenate([used, scene[b]])
        key_m = np.concatenate([np.full(len(used), -1), m])
        key_r = np.concatenate([np.zeros(len(used), np.int64), b * p + j])
        self._fh.write(textout.squeeze(block[np.lexsort((key_r, key_m, key_scene))]))
        self.rows += n
        self.windows += B
        return n


def write_predictions_csv(path, pred, agent_id, start_frame, last_frame, frame_step, *, decimals=4) -> int:
    """Write predictions as our CSV; returns the number of rows.

    Args: pred [B, p, 2] or [B, k, p, 2] world metres; agent_id [B]; start_frame, last_frame [B]
    in the file's numbering; frame_step file frames per step (step j at ``last_frame + j *
    frame_step``). Columns agent_id, start_frame, [sample], frame, step, x, y."""
    pred, agent_id, start_frame, last_frame = _check_pred(pred, agent_id, start_frame, last_frame)
    with PredictionWriter(path, fmt="csv", k=pred.shape[1], decimals=decimals) as w:
        return w.write(pred, agent_id, start_frame, last_frame, frame_step)


def write_predictions_ndjson(path, pred, agent_id, start_frame, last_frame, frame_step, *, fps=DEFAULT_FPS,
                             decimals=None) -> int:
    """Write predictions as TrajNet++ ndjson (arguments as ``write_predictions_csv``); returns the
    track rows. Window b is scene b (p = its agent, s = start_frame, e = its last predicted frame)."""
    pred, agent_id, start_frame, last_frame = _check_pred(pred, agent_id, start_frame, last_frame)
    with PredictionWriter(path, fmt="ndjson", k=pred.shape[1], decimals=decimals, fps=fps) as w:
        return w.write(pred, agent_id, start_frame, last_frame, frame_step)
