"""Track files in every format pfmap reads and writes, their frame rates, and the guard against
predicting on bundled data. Host-side NumPy/pandas; nothing here runs under ``jax.jit``.

Formats (``read_tracks``; chosen by ``fmt`` or by the file name, a trailing ``.gz`` decompressed):

``text``    4-column whitespace ``frame agent_id x y`` (ETH/UCY, Social-GAN): any other extension.
``csv``     headed CSV (``.csv``): columns frame, agent_id, x, y under common aliases
            (``CSV_ALIASES``, case-insensitive); other columns are ignored with a note.
``ndjson``  TrajNet++ (``.ndjson``, ``.json``): one JSON object a line,
            ``{"scene": {"id", "p", "s", "e", "fps", "tag"}}`` and ``{"track": {"f", "p", "x", "y"}}``.

Every problem with an input raises ``DataError`` with a one-line message naming the file and,
where one is to blame, the line. Every format gets the same checks: a number in every field,
no NaN or infinity, integer frame numbers, one row per (frame, agent), a file with data.

Conventions
-----------
*fps* is samples per second, as in TrajNet++'s scene rows. It comes from the ``fps`` argument
(``--fps``) if given, which wins over the file's own with a note; else from the ndjson scene rows
(all must agree); else it is 2.5, the ETH/UCY convention, with a note on stderr.

*frame step* is the smallest difference between consecutive frame numbers of one agent's track
(10 in ETH/UCY, 20 in Grand Central); one step is ``1/fps`` seconds. A file where no agent is
seen twice falls back to the smallest difference between consecutive distinct frame numbers of
the file (1 when it has one frame). Per agent rather than over the whole file, because agents
annotated at the same rate but at offset frames (0, 10, 20 and 5, 15, 25) have a step of 10,
not 5. Every frame difference inside a track must be a multiple of the step, else a one-line
error says what to pass. A difference above one step is a *gap*: the track is split there.

*Model rate*: the model works at 0.4 s per step. ``to_model_rate`` returns a file already on a
0.4 s grid unchanged; any other file is resampled onto the grid ``origin + k * m`` (``origin``
the first frame of the file, ``m = 0.4 * fps * frame_step`` file frames) by linear
interpolation inside each gap-free segment of each track, never across a gap and never
extrapolated. Output frame numbers are the file's own when ``m`` is an integer (10 Hz with
step 1: every 4th frame; 1.25 Hz with step 20: every 10 frames, half of them new). When ``m``
is a fraction ``num/den`` (1.25 Hz with step 1: 0.5 frames), the table's frames are the file's
multiplied by ``den`` (still int64, exact); ``RateInfo.file_frame`` maps them back to the file's
numbering (then fractional), and the prediction writers write those.

*Writers*: ``write_ndjson`` (observed tracks, exact positions: a round trip gives the same
table), ``write_predictions_ndjson`` (TrajNet++ prediction rows with ``prediction_number`` and
``scene_id``, one scene row per predicted sample, as TrajNet++'s own writer) and
``write_predictions_csv`` (``agent_id, start_frame, [sample,] frame, step, x, y``);
``read_predictions`` reads either back for scoring.

*Self-matching guard*: ``bundled_overlap`` names the bundled sequences whose tracks are in a
table, by content: positions rounded to 1 cm (TrajNet++'s own rounding) are hash-joined with
each bundled sequence's; an input agent belongs to a sequence when at least 8 of its distinct
positions (an observation window's worth) and at least 20% of them are that sequence's.
Frame numbers, agent ids and row order play no part. Measured over the 56 ordered pairs of
different bundled sequences, no agent of one shares more than 7 distinct positions with
another, and none sharing 4 or more shares over 5.3% of its own; a copy of a bundled sequence
shares 100% at 2.5 Hz, 50% once resampled from 1.25 Hz, 25% at 10 Hz (100% resampled).
"""
from __future__ import annotations

import csv
import dataclasses
import functools
import gzip
import io as _io
import json
import math
from fractions import Fraction
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from pfmap_jax.errors import DataError

COLUMNS = ("frame", "agent_id", "x", "y")
MODEL_DT = 0.4  # seconds per model step (2.5 Hz, ETH/UCY)
DEFAULT_FPS = 2.5  # samples per second assumed for text and CSV files
FORMATS = ("text", "csv", "ndjson")
_FMT_ALIASES = {"text": "text", "txt": "text", "csv": "csv", "ndjson": "ndjson", "json": "ndjson", "trajnet": "ndjson"}

CSV_ALIASES = {
    "frame": ("frame", "frame_id", "frameid", "frame_number", "frame_num", "f"),
    "agent_id": (
        "agent_id", "agentid", "agent", "id", "ped_id", "pedid", "pedestrian_id", "pedestrian",
        "person_id", "person", "track_id", "trackid", "track", "p", "pid", "object_id", "obj_id",
    ),
    "x": ("x", "pos_x", "x_m", "px", "position_x", "world_x"),
    "y": ("y", "pos_y", "y_m", "py", "position_y", "world_y"),
}
_TIME_NAMES = ("t", "time", "timestamp", "time_s", "seconds")
PRED_ALIASES = {
    "agent_id": CSV_ALIASES["agent_id"],
    "start_frame": ("start_frame", "startframe", "first_frame"),
    "sample": ("sample", "prediction_number", "pred_number", "mode"),
    "step": ("step",),
    "frame": CSV_ALIASES["frame"],
    "x": CSV_ALIASES["x"],
    "y": CSV_ALIASES["y"],
}


@dataclasses.dataclass(frozen=True)
class Tracks:
    """What ``read_tracks`` returns.

    table       DataFrame frame (int64), agent_id (float64), x, y (float64), sorted by (frame, agent_id)
    fps         samples per second (float); one frame step is 1/fps seconds
    frame_step  int: the smallest frame difference inside one agent's track (module docstring)
    fmt         'text', 'csv' or 'ndjson'
    scenes      ndjson scene rows as dicts id, p, s, e, fps, tag (None where absent) and line
                (its line number); [] for text and CSV
    notes       one-line strings for stderr, each starting 'note: '
    path        the file read
    fps_source  'argument', 'file' or 'default'
    """

    table: pd.DataFrame
    fps: float
    frame_step: int
    fmt: str
    scenes: list = dataclasses.field(default_factory=list)
    notes: list = dataclasses.field(default_factory=list)
    path: str = ""
    fps_source: str = "default"


@dataclasses.dataclass(frozen=True)
class RateInfo:
    """How ``to_model_rate`` mapped a file onto the 0.4 s grid.

    fps, frame_step  the file's (as in ``Tracks``)
    model_step       file frames per 0.4 s step: ``0.4 * fps * frame_step`` (int when whole)
    frame_scale      table frame = file frame * frame_scale (1 unless model_step is fractional)
    table_step       table frames per 0.4 s step (int; = model_step * frame_scale)
    origin           file frame of the grid's first point (the file's first frame)
    resampled        False when the table came back unchanged
    notes            one-line strings for stderr
    """

    fps: float
    frame_step: int
    model_step: float
    frame_scale: int
    table_step: int
    origin: int
    resampled: bool
    notes: list

    def file_frame(self, frame):
        """Table frame numbers -> the file's numbering (int64 when frame_scale is 1, else float64)."""
        frame = np.asarray(frame)
        if self.frame_scale == 1:
            return frame.astype(np.int64)
        return frame.astype(np.float64) / self.frame_scale


# ----------------------------------------------------------------------------------- reading


def check_fps(fps) -> float:
    """A user's ``--fps`` value as a float, or a one-line ``DataError`` saying what to pass."""
    bad = isinstance(fps, bool)
    try:
        val = float(fps)
    except (TypeError, ValueError):
        bad = True
    if bad or not math.isfinite(val) or val <= 0:
        raise DataError(
            f"--fps must be a positive number of samples per second (e.g. --fps 2.5 for ETH/UCY, "
            f"--fps 10 for a 10 Hz file), got {fps!r}"
        )
    return val


def _check_frame_step(step) -> int:
    ok = not isinstance(step, bool) and isinstance(step, (int, np.integer, float, str))
    try:
        val = float(step)
    except (TypeError, ValueError):
        ok = False
    if not ok or not math.isfinite(val) or val < 1 or val % 1:
        raise DataError(f"--frame-step must be a positive whole number of frames, got {step!r}")
    return int(val)


def _format_of(path: Path, fmt) -> str:
    if fmt is not None:
        key = str(fmt).lower()
        if key not in _FMT_ALIASES:
            raise DataError(f"unknown format {fmt!r}; choose from {', '.join(FORMATS)}")
        return _FMT_ALIASES[key]
    suffixes = [s.lower() for s in path.suffixes]
    if suffixes and suffixes[-1] == ".gz":
        suffixes = suffixes[:-1]
    ext = suffixes[-1] if suffixes else ""
    return {".ndjson": "ndjson", ".json": "ndjson", ".csv": "csv"}.get(ext, "text")


def _read_text(path: Path) -> str:
    if not path.is_file():
        raise DataError(f"{path}: no such file")
    try:
        if path.suffix.lower() == ".gz":
            with gzip.open(path, "rt") as fh:
                return fh.read()
        return path.read_text()
    except (OSError, UnicodeDecodeError, EOFError) as err:
        raise DataError(f"{path}: cannot read ({err.__class__.__name__})") from None


def _text_kind(val: str) -> str:
    if val == "":
        return "empty"
    return "NaN" if val.lower() == "nan" else "non-numeric"


def _validate(path, raw: dict, num: dict, line_no, lines, *, where="column", names=None,
              show=repr, kind=_text_kind, ints=("frame",), unique=("frame", "agent_id")):
    """The checks every format shares, on parallel columns; returns a DataFrame of ``num``.

    ``raw[c]`` holds the field as written (for messages), ``num[c]`` its float value or NaN
    where it is not a number. ``names[c]`` is the column's name in the file.
    """
    names = names or {c: c for c in num}
    cols = list(num)
    df = pd.DataFrame(num)
    bad = df.isna().any(axis=1).to_numpy()
    if bad.any():
        r = int(np.argmax(bad))
        col = next(c for c in cols if pd.isna(df[c].iloc[r]))
        val = raw[col][r]
        raise DataError(f"{path}:{line_no[r]}: {kind(val)} value {show(val)} in {where} {names[col]}")
    vals = df.to_numpy()
    inf = ~np.isfinite(vals).all(axis=1)
    if inf.any():
        r = int(np.argmax(inf))
        raise DataError(f"{path}:{line_no[r]}: infinite value in line {lines[line_no[r] - 1].strip()!r}")
    for c in ints:
        big = np.abs(df[c].to_numpy()) > 2**53
        if big.any():
            r = int(np.argmax(big))
            what = "frame number" if c == "frame" else names[c]
            raise DataError(f"{path}:{line_no[r]}: {what} {show(raw[c][r])} is too large (at most 2**53 = {2**53})")
        frac = df[c].to_numpy() % 1 != 0
        if frac.any():
            r = int(np.argmax(frac))
            what = "frame number" if c == "frame" else names[c]
            raise DataError(f"{path}:{line_no[r]}: {what} {show(raw[c][r])} is not an integer")
        df[c] = df[c].astype(np.int64)
    if unique:
        dup = df.duplicated(subset=list(unique)).to_numpy()
        if dup.any():
            r = int(np.argmax(dup))
            if tuple(unique) == ("frame", "agent_id"):
                what = f"frame {df['frame'].iloc[r]} agent {df['agent_id'].iloc[r]:g}"
            else:
                what = " ".join(f"{names[c]} {df[c].iloc[r]:g}" for c in unique)
            raise DataError(f"{path}:{line_no[r]}: duplicate row for {what}")
    return df


def _line_count(text: str) -> int:
    return text.count("\n") + (0 if text.endswith("\n") or not text else 1)


def _fast(text, *, sep):
    """The C parser's float table of a headerless file when it is clean, else None (the
    careful path then finds the first problem and names its line). Clean: every line a row
    (no blank lines, so line numbers are 1..N), no missing, non-numeric or infinite value.
    Same values as the careful path (pandas' default float parser, which ``pd.to_numeric``
    uses too)."""
    try:
        df = pd.read_csv(_io.StringIO(text), sep=sep, header=None, engine="c", dtype=np.float64)
    except (ValueError, pd.errors.ParserError, pd.errors.EmptyDataError, IndexError):
        return None
    if len(df) != _line_count(text):
        return None
    vals = df.to_numpy(np.float64)
    if not np.isfinite(vals).all():
        return None
    return vals


class _LazyRaw:
    """``raw[col][r]`` of a file read by the C parser: the field as written, split out of its
    line only when a message needs it."""

    def __init__(self, text, line_no, sep, index):
        self._text, self._line_no, self._sep, self._index = text, line_no, sep, index
        self._lines = None

    def __getitem__(self, col):
        outer = self

        class _Col:
            def __getitem__(self, r):
                if outer._lines is None:
                    outer._lines = outer._text.splitlines()
                line = outer._lines[outer._line_no[r] - 1]
                return _split_rows([line], outer._sep)[0][outer._index[col]].strip()

        return _Col()


def _parse_text(path, text):
    """Today's 4-column rules (``io.read_trajectories``), message for message: the C parser on a
    clean file, else today's careful code, which finds the first problem."""
    vals = _fast(text, sep=r"\s+") if '"' not in text else None
    if vals is not None and vals.shape[1] == 4 and len(vals) and not (vals[:, 0] % 1).any():
        num = {c: vals[:, i] for i, c in enumerate(COLUMNS)}
        line_no = np.arange(1, len(vals) + 1)
        raw = _LazyRaw(text, line_no, None, {c: i for i, c in enumerate(COLUMNS)})
        return _validate(path, raw, num, line_no, None), line_no, []
    lines = text.splitlines()
    numbered = [(n, ln) for n, ln in enumerate(lines, start=1) if ln.strip()]
    if not numbered:
        raise DataError(f"{path}: empty file (expected lines 'frame agent_id x y')")
    for n, ln in numbered:
        if len(ln.split()) != 4:
            raise DataError(f"{path}:{n}: expected 4 fields 'frame agent_id x y', got {len(ln.split())}")
    frame = pd.read_csv(
        _io.StringIO("\n".join(ln for _, ln in numbered)), sep=r"\s+", header=None, names=list(COLUMNS),
        dtype=str, keep_default_na=False,
    )
    line_no = np.array([n for n, _ in numbered])
    raw = {c: frame[c].tolist() for c in COLUMNS}
    num = {c: pd.to_numeric(frame[c], errors="coerce").to_numpy(np.float64) for c in COLUMNS}
    return _validate(path, raw, num, line_no, lines), line_no, []


def _sep_of(head: str):
    """The delimiter of a headed file, from its header line: ',', tab, ';' or None (whitespace)."""
    return next((c for c in (",", "\t", ";") if c in head), None)


def _split_rows(lines, sep):
    if sep is None:
        return [ln.split() for ln in lines]
    return list(csv.reader(lines, delimiter=sep, skipinitialspace=True))


def _columns(path, n_head, header, aliases, required):
    """Map canonical names -> header index. Missing or doubly named columns raise."""
    lowered = [h.strip().strip('"').strip("'").lower() for h in header]
    found, missing = {}, []
    for canon, names in aliases.items():
        hits = [i for i, h in enumerate(lowered) if h in names]
        if len(hits) > 1:
            both = " and ".join(header[i].strip() for i in hits)
            raise DataError(f"{path}:{n_head}: columns {both} both name the {canon} column; rename or drop one")
        if hits:
            found[canon] = hits[0]
        elif canon in required:
            missing.append(canon)
    if missing:
        shown = ", ".join(h.strip() for h in header)
        hint = ""
        if "frame" in missing and any(h in _TIME_NAMES for h in lowered):
            hint = " (a time column in seconds is not a frame number: convert it to frames and pass --fps)"
        expect = "; ".join(f"{c}: {'/'.join(aliases[c][:5])}" for c in missing)
        raise DataError(
            f"{path}:{n_head}: no {', '.join(missing)} column in the header ({shown}){hint}; "
            f"expected columns {', '.join(required)} (names accepted, case-insensitive, {expect})"
        )
    return found


def _parse_delimited(path, text, aliases, required, what):
    lines = text.splitlines()
    n_head = next((n for n, ln in enumerate(lines, start=1) if ln.strip()), None)
    if n_head is None:
        raise DataError(f"{path}: empty file (expected a header line naming {what} and data rows)")
    sep = _sep_of(lines[n_head - 1])
    header = _split_rows([lines[n_head - 1]], sep)[0]
    found = _columns(path, n_head, header, aliases, required)
    names = {c: header[i].strip() for c, i in found.items()}
    extra = [h.strip() for i, h in enumerate(header) if i not in found.values()]
    if n_head == 1 and len(lines) > 1:
        try:  # the C parser when the file is clean (see _fast); else the careful path below
            df = pd.read_csv(
                _io.StringIO(text), sep=sep or r"\s+", header=None, skiprows=1, names=list(range(len(header))),
                index_col=False, engine="c", skipinitialspace=True,
                dtype={i: np.float64 for i in found.values()},
                quoting=csv.QUOTE_NONE if sep is None else csv.QUOTE_MINIMAL,
            )
        except (ValueError, pd.errors.ParserError, pd.errors.EmptyDataError, IndexError):
            df = None
        if df is not None and len(df) + 1 == _line_count(text) and not df.isna().to_numpy().any():
            num = {c: df[i].to_numpy(np.float64) for c, i in found.items()}
            if all(np.isfinite(v).all() for v in num.values()):
                line_no = np.arange(2, len(df) + 2)
                return None, line_no, _LazyRaw(text, line_no, sep, found), num, names, extra
    numbered = [(n, ln) for n, ln in enumerate(lines, start=1) if ln.strip() and n > n_head]
    if not numbered:
        raise DataError(f"{path}: no data rows after the header on line {n_head}")
    data = _split_rows([ln for _, ln in numbered], sep)
    for (n, _), row in zip(numbered, data):
        if len(row) != len(header):
            raise DataError(f"{path}:{n}: expected {len(header)} fields like the header, got {len(row)}")
    line_no = np.array([n for n, _ in numbered])
    raw = {c: [row[i].strip() for row in data] for c, i in found.items()}
    num = {c: pd.to_numeric(pd.Series(v, dtype=object), errors="coerce").to_numpy(np.float64) for c, v in raw.items()}
    return lines, line_no, raw, num, names, extra


def _parse_csv(path, text):
    lines, line_no, raw, num, names, extra = _parse_delimited(path, text, CSV_ALIASES, COLUMNS, "frame, agent_id, x, y")
    df = _validate(path, raw, num, line_no, lines, names=names)
    notes = []
    if extra:
        used = ", ".join(names[c] for c in COLUMNS)
        notes.append(f"note: {path}: ignored column(s) {', '.join(extra)} (read {used})")
    return df, line_no, notes


def _json_show(v) -> str:
    try:
        return json.dumps(v)
    except (TypeError, ValueError):
        return repr(v)


def _json_kind(v) -> str:
    return "NaN" if isinstance(v, float) and math.isnan(v) else "non-numeric"


def _json_num(values) -> np.ndarray:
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


def _ndjson_rows(path, text, *, predictions: bool):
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
                    raise DataError(f"{path}:{n}: scene {k} must be a number, got {_json_show(row[k])}")
            fps = row.get("fps")
            if fps is not None and (type(fps) not in (int, float) or not math.isfinite(fps) or fps <= 0):
                raise DataError(f"{path}:{n}: scene fps must be a positive number of samples per second, got {_json_show(fps)}")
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


def _parse_ndjson(path, text):
    lines, scenes, tracks, line_no = _ndjson_rows(path, text, predictions=False)
    if not tracks:
        what = "only scene rows, no" if scenes else "no"
        raise DataError(
            f"{path}: empty file ({what} track rows; expected TrajNet++ ndjson rows "
            f"{{\"track\": {{\"f\", \"p\", \"x\", \"y\"}}}})"
        )
    keys = {"frame": "f", "agent_id": "p", "x": "x", "y": "y"}
    raw = {c: [t[k] for t in tracks] for c, k in keys.items()}
    num = {c: _json_num(v) for c, v in raw.items()}
    df = _validate(path, raw, num, line_no, lines, where="field", names=keys, show=_json_show, kind=_json_kind)
    return df, line_no, [], scenes


def _frame_step(path, df, line_no, override):
    """(step, message-ready facts) with the divisibility check; see the module docstring."""
    f = df["frame"].to_numpy()
    a = df["agent_id"].to_numpy()
    order = np.lexsort((f, a))
    fs, as_ = f[order], a[order]
    same = as_[1:] == as_[:-1]
    d = np.diff(fs)[same]
    notes = []
    if override is not None:
        step = override
    elif d.size:
        step = int(d.min())
    else:
        u = np.unique(f)
        step = int(np.diff(u).min()) if len(u) > 1 else 1
        notes.append(
            f"note: {path}: no agent is seen twice; the frame step is taken as {step}"
            + (" (the smallest difference between frame numbers)" if len(u) > 1 else " (one frame only)")
        )
    bad = d % step != 0
    if bad.any():
        later = order[1:][same][bad]
        earlier = order[:-1][same][bad]
        i = int(np.argmin(line_no[later]))
        r, r0 = later[i], earlier[i]
        g = int(np.gcd.reduce(d))
        how = (
            f"the frame step {step} given does not divide it; pass a step that divides every frame "
            f"difference inside a track (their greatest common divisor is {g})"
            if override is not None else
            f"not a multiple of the frame step {step} (the smallest frame difference inside any track); "
            f"the tracks mix sampling rates: resample the file to one rate, or pass --frame-step {g} "
            f"with the --fps of that step"
        )
        raise DataError(
            f"{path}:{line_no[r]}: agent {a[r]:g} goes from frame {f[r0]} to {f[r]} ({f[r] - f[r0]} frames), {how}"
        )
    return step, notes


def _median_speed(df, step, fps):
    """Median speed (m/s) over consecutive one-step pairs of the same agent, or None."""
    s = df.sort_values(["agent_id", "frame"], kind="stable")
    a, f = s["agent_id"].to_numpy(), s["frame"].to_numpy()
    xy = s[["x", "y"]].to_numpy()
    one = (a[1:] == a[:-1]) & (np.diff(f) == step)
    if not one.any():
        return None
    return float(np.median(np.linalg.norm(np.diff(xy, axis=0)[one], axis=1)) * fps)


def read_tracks(path, *, fmt=None, fps=None, frame_step=None) -> Tracks:
    """Read a track file in any supported format (module docstring) -> ``Tracks``.

    ``fps`` (samples per second) overrides the file's rate; ``frame_step`` (file frames per
    sample) overrides the detected step. Raises ``DataError`` with a one-line message.
    """
    path = Path(path)
    if fps is not None:
        fps = check_fps(fps)
    if frame_step is not None:
        frame_step = _check_frame_step(frame_step)
    kind = _format_of(path, fmt)
    text = _read_text(path)
    scenes = []
    if kind == "text":
        df, line_no, notes = _parse_text(path, text)
    elif kind == "csv":
        df, line_no, notes = _parse_csv(path, text)
    else:
        df, line_no, notes, scenes = _parse_ndjson(path, text)
    step, step_notes = _frame_step(path, df, line_no, frame_step)
    notes = notes + step_notes

    file_rates = [(sc["fps"], sc["line"], sc["id"]) for sc in scenes if sc["fps"] is not None]
    if fps is not None:
        source = "argument"
        differ = sorted({r for r, _, _ in file_rates if not math.isclose(r, fps, rel_tol=1e-9)})
        if differ:
            shown = ", ".join(f"{r:g}" for r in differ)
            notes.append(f"note: {path}: --fps {fps:g} overrides the fps {shown} of the file's scene rows")
    elif file_rates:
        source = "file"
        fps, n0, id0 = float(file_rates[0][0]), file_rates[0][1], file_rates[0][2]
        for r, n, sid in file_rates[1:]:
            if not math.isclose(r, fps, rel_tol=1e-9):
                raise DataError(
                    f"{path}:{n}: scene {sid:g} has fps {r:g} but scene {id0:g} (line {n0}) has {fps:g}; "
                    f"a file has one rate: pass --fps to choose it"
                )
    else:
        source = "default"
        fps = DEFAULT_FPS
        v = _median_speed(df, step, fps)
        speed = f"; median speed {v:.2f} m/s at that rate" if v is not None else ""
        notes.append(
            f"note: {path}: no frame rate in the file; assuming {DEFAULT_FPS:g} samples per second, the "
            f"ETH/UCY convention (one step of {step} frames = {1 / DEFAULT_FPS:g} s{speed}); pass --fps if "
            f"it was sampled at another rate"
        )
    table = df.sort_values(["frame", "agent_id"], kind="stable").reset_index(drop=True)
    return Tracks(table=table, fps=float(fps), frame_step=int(step), fmt=kind, scenes=scenes,
                  notes=notes, path=str(path), fps_source=source)


# ------------------------------------------------------------------------------ frame rates


def _model_step(fps: float, frame_step: int, dt: float = MODEL_DT):
    """File frames per model step as an exact Fraction (and the float it approximates)."""
    exact = dt * fps * frame_step
    frac = Fraction(exact).limit_denominator(1000)
    if frac == 0:
        raise DataError(
            f"--fps {fps:g} with a frame step of {frame_step} makes 0.4 s {exact:.3g} frames of the file, "
            f"too small to resample; pass the fps of the annotations (samples per second)"
        )
    return frac, exact


def to_model_rate(tracks: Tracks):
    """``(table, RateInfo)``: the tracks on the model's 0.4 s grid (module docstring).

    Unchanged when the file already is on the grid (its step is 0.4 s and every frame is the
    first frame plus a whole number of steps); otherwise linearly interpolated inside each
    gap-free segment of each agent's track, never across a gap and never extrapolated.
    """
    t = tracks.table
    path, fps, step = tracks.path, tracks.fps, tracks.frame_step
    ms, exact = _model_step(fps, step)
    f = t["frame"].to_numpy(np.int64)
    t0 = int(f.min())
    if ms == step and not ((f - t0) % step).any():
        info = RateInfo(fps, step, int(step), 1, int(step), t0, False, [])
        return t.copy(), info
    num, den = ms.numerator, ms.denominator
    if den > 1 and np.abs(f).max() > 2**62 // den:
        raise DataError(f"{path}: frame numbers up to {np.abs(f).max()} are too large to resample at {fps:g} fps")
    a = t["agent_id"].to_numpy()
    order = np.lexsort((f, a))
    f, a = f[order], a[order]
    x, y = t["x"].to_numpy()[order], t["y"].to_numpy()[order]
    T = f * den  # source times in table units (exact integers)
    new = np.r_[True, (a[1:] != a[:-1]) | (np.diff(f) > step)]
    gaps = int(np.sum(new[1:] & (a[1:] == a[:-1])))
    seg = np.cumsum(new) - 1
    starts = np.flatnonzero(new)
    ends = np.r_[starts[1:], len(f)] - 1
    base = t0 * den
    k_lo = -((base - T[starts]) // num)  # ceil((T_start - base) / num)
    k_hi = (T[ends] - base) // num
    cnt = np.maximum(k_hi - k_lo + 1, 0)
    q_seg = np.repeat(np.arange(len(starts)), cnt)
    first = np.cumsum(cnt) - cnt
    q_k = k_lo[q_seg] + (np.arange(int(cnt.sum())) - first[q_seg])
    Q = base + q_k * num
    # one increasing key over all segments: offset of the segment + time inside it
    span = T[ends] - T[starts]
    off = np.r_[0, np.cumsum(span + 1)[:-1]]
    src_key = off[seg] + (T - T[starts][seg])
    q_key = off[q_seg] + (Q - T[starts][q_seg])
    left = np.searchsorted(src_key, q_key, side="right") - 1
    right = np.minimum(left + 1, ends[q_seg])
    dT = T[right] - T[left]
    w = np.where(dT > 0, (Q - T[left]) / np.where(dT > 0, dT, 1), 0.0)
    out = pd.DataFrame({
        "frame": Q.astype(np.int64),
        "agent_id": a[left],
        "x": x[left] + w * (x[right] - x[left]),
        "y": y[left] + w * (y[right] - y[left]),
    }).sort_values(["frame", "agent_id"], kind="stable").reset_index(drop=True)
    n_agents = len(np.unique(a))
    dropped = n_agents - len(np.unique(out["agent_id"].to_numpy()))
    m_txt = f"{num}" if den == 1 else f"{num}/{den}"
    how = ("by linear interpolation inside each agent's observed span, never extrapolated: "
           f"{len(t)} rows -> {len(out)}")
    if ms == step:
        note = (f"note: {path}: some tracks are annotated between the 0.4 s steps counted from the first "
                f"frame {t0}; all are put onto those steps {how}")
    else:
        note = (f"note: {path}: resampled from {fps:g} to {1 / MODEL_DT:g} samples per second (0.4 s = "
                f"{m_txt} frames of the file) {how}")
    if gaps:
        note += f"; {gaps} gap(s) inside tracks (frame differences above {step}) kept, never interpolated across"
    if dropped:
        note += f"; {dropped} of {n_agents} agents have no sample on the 0.4 s grid and are left out"
    if den > 1:
        note += f"; frame numbers are the file's times {den} (file frame = frame / {den})"
    if not math.isclose(float(ms), exact, rel_tol=1e-9):
        note += f"; 0.4 s taken as {m_txt} frames (asked {exact:.9g})"
    notes = [note]
    info = RateInfo(fps, step, num if den == 1 else num / den, den, num, t0, True, notes)
    return out, info


# ---------------------------------------------------------------------------------- writers


def _open_write(path):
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


def _whole(v):
    """int64 if every value is whole, else float64."""
    v = np.asarray(v)
    if v.dtype.kind in "iu":
        return v.astype(np.int64)
    v = v.astype(np.float64)
    return v.astype(np.int64) if np.all(v % 1 == 0) else v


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
    with _open_write(path) as fh:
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
    frame = _whole(last_frame[b] + step * frame_step)
    return dict(b=b, sample=sample, step=step, frame=frame, agent_id=agent_id[b],
                start_frame=_whole(start_frame[b]), x=pred[..., 0].ravel(), y=pred[..., 1].ravel(), k=k, p=p, B=B)


def write_predictions_csv(path, pred, agent_id, start_frame, last_frame, frame_step, *, float_format="%.4f") -> int:
    """Write predictions as our CSV; returns the number of rows.

    pred [B, p, 2] (world metres) or [B, k, p, 2] (k samples); agent_id [B]; start_frame [B]
    (first observed frame) and last_frame [B] (last observed frame), both in the file's own
    numbering (``RateInfo.file_frame``); frame_step: file frames per prediction step
    (``RateInfo.model_step``). Step j (1..p) is at frame ``last_frame + j * frame_step``.
    Columns: agent_id, start_frame, [sample 0..k-1 when k > 1], frame, step, x, y.
    """
    d = _pred_arrays(pred, agent_id, start_frame, last_frame, frame_step)
    cols = {"agent_id": _whole(d["agent_id"]), "start_frame": d["start_frame"]}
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
          + ', "s": ' + _num_str(_whole(np.asarray(start_frame).reshape(-1))) + ', "e": ' + _num_str(last)
          + f', "fps": {_json_value(fps)}, "tag": 0}}}}')
    tr = _track_lines(d["frame"], d["agent_id"], d["x"], d["y"],
                      extra_cols=(("prediction_number", d["sample"]), ("scene_id", sid[d["b"]])))
    # each scene row followed by its tracks
    order = np.argsort(np.r_[np.arange(B) * (k * p + 1), np.arange(B * k * p) + d["b"] + 1], kind="stable")
    lines = pd.concat([sc, tr], ignore_index=True).to_numpy()[order]
    with _open_write(path) as fh:
        fh.write("\n".join(lines) + "\n")
    return B * k * p


def read_predictions(path, *, fmt=None) -> pd.DataFrame:
    """A predictions file (our CSV or TrajNet++ ndjson) -> DataFrame.

    Columns agent_id (float64), start_frame, sample (int64, 0 without a sample column), step
    (int64, 1..p), frame, x, y (float64); ndjson adds scene_id (int64, -1 without one). frame
    and start_frame are int64 when whole, else float64 (fractional, or NaN where the file has
    none: a CSV without a frame column, an ndjson scene without a scene row). In ndjson,
    sample = prediction_number, start_frame = the scene row's ``s`` and step = the rank of
    the frame within (scene_id, sample, agent). Sorted by agent_id, start_frame, sample, step.
    """
    path = Path(path)
    kind = _format_of(path, fmt)
    text = _read_text(path)
    if kind == "ndjson":
        return _read_pred_ndjson(path, text)
    lines, line_no, raw, num, names, _ = _parse_delimited(
        path, text, PRED_ALIASES, ("agent_id", "start_frame", "step", "x", "y"), "agent_id, start_frame, step, x, y"
    )
    ints = [c for c in ("start_frame", "sample", "step") if c in num]
    df = _validate(path, raw, num, line_no, lines, names=names, ints=(), unique=())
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
    df["start_frame"] = _whole(df["start_frame"].to_numpy())
    df["frame"] = _whole(df["frame"].to_numpy()) if not df["frame"].isna().any() else df["frame"]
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
    lines, scenes, tracks, line_no = _ndjson_rows(path, text, predictions=True)
    if not tracks:
        raise DataError(f"{path}: no prediction rows (expected TrajNet++ track rows with prediction_number)")
    keys = {"frame": "f", "agent_id": "p", "x": "x", "y": "y", "sample": "prediction_number", "scene_id": "scene_id"}
    raw = {c: [t.get(k, t.get("pred_number")) if c == "sample" else t.get(k, -1 if c == "scene_id" else None)
               for t in tracks] for c, k in keys.items()}
    num = {c: _json_num(v) for c, v in raw.items()}
    df = _validate(path, raw, num, line_no, lines, where="field", names=keys, show=_json_show, kind=_json_kind,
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
    df["start_frame"] = _whole(df["scene_id"].map(start).astype(np.float64).to_numpy())
    df["frame"] = _whole(df["frame"].to_numpy())
    df = df.sort_values(["scene_id", "sample", "agent_id", "frame"], kind="stable")
    df["step"] = df.groupby(["scene_id", "sample", "agent_id"], sort=False).cumcount().to_numpy() + 1
    df = df[["agent_id", "start_frame", "sample", "step", "frame", "x", "y", "scene_id"]]
    return df.sort_values(["agent_id", "start_frame", "sample", "step", "scene_id"], kind="stable").reset_index(drop=True)


# ------------------------------------------------------------------------ self-matching guard

OVERLAP_RESOLUTION = 0.01  # metres: positions compared on a 1 cm grid (TrajNet++ rounds to 2 decimals)
OVERLAP_MIN_POSITIONS = 8  # an agent counts with at least this many distinct positions found ...
OVERLAP_MIN_FRACTION = 0.2  # ... that are at least this fraction of its distinct positions


def bundled_root() -> Path:
    """Folder of the bundled ETH/UCY copy."""
    return Path(str(resources.files("pfmap_jax") / "data" / "eth_ucy"))


def _position_keys(x, y) -> tuple[np.ndarray, np.ndarray]:
    """(keys, ok): one int64 per position on the 1 cm grid; ok False for coordinates off the key range."""
    xi = np.rint(np.asarray(x, np.float64) / OVERLAP_RESOLUTION)
    yi = np.rint(np.asarray(y, np.float64) / OVERLAP_RESOLUTION)
    ok = np.isfinite(xi) & np.isfinite(yi) & (np.abs(xi) < 2**30) & (np.abs(yi) < 2**30)
    xi = np.where(ok, xi, 0).astype(np.int64) + 2**30
    yi = np.where(ok, yi, 0).astype(np.int64) + 2**30
    return (xi << 32) | yi, ok


@functools.lru_cache(maxsize=4)
def _bundled_keys(root: str) -> tuple[tuple[str, ...], pd.DataFrame]:
    """Stems of ``all/*.txt`` and a frame (key, stem index) of their distinct positions."""
    stems, parts = [], []
    for i, p in enumerate(sorted(Path(root, "all").glob("*.txt"))):
        df = pd.read_csv(p, sep=r"\s+", header=None, names=list(COLUMNS), usecols=[2, 3])
        keys, ok = _position_keys(df["x"].to_numpy(), df["y"].to_numpy())
        stems.append(p.stem)
        parts.append(pd.DataFrame({"key": np.unique(keys[ok]), "stem": i}))
    table = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame({"key": [], "stem": []})
    return tuple(stems), table


def overlap_counts(table: pd.DataFrame, *, root=None) -> pd.DataFrame:
    """Per bundled sequence with any matching agent: stem, agents (input agents matched to it),
    rows (the input rows of those agents) and fraction (rows / input rows), most rows first.

    An input agent matches a bundled sequence when at least ``OVERLAP_MIN_POSITIONS`` of its
    distinct positions, and at least ``OVERLAP_MIN_FRACTION`` of them, rounded to 1 cm, are
    positions of that sequence. Frame numbers and agent ids play no part (renumbered or
    relabelled copies match), nor does the row order (any subset matches, a train or val part
    too). A hash join over distinct positions: linear in the input.
    """
    stems, ref = _bundled_keys(str(root or bundled_root()))
    keys, ok = _position_keys(table["x"].to_numpy(), table["y"].to_numpy())
    agents = table["agent_id"].to_numpy()
    pos = pd.DataFrame({"agent": agents[ok], "key": keys[ok]}).drop_duplicates()
    n_pos = pos.groupby("agent").size()
    hits = pos.merge(ref, on="key", how="inner").groupby(["agent", "stem"]).size().rename("hits").reset_index()
    hits["n"] = n_pos.reindex(hits["agent"]).to_numpy()
    hit = hits[(hits["hits"] >= OVERLAP_MIN_POSITIONS) & (hits["hits"] >= OVERLAP_MIN_FRACTION * hits["n"])]
    if hit.empty:
        return pd.DataFrame({"stem": pd.Series([], dtype=object), "agents": pd.Series([], dtype=np.int64),
                             "rows": pd.Series([], dtype=np.int64), "fraction": pd.Series([], dtype=np.float64)})
    rows_of = pd.Series(agents).value_counts()
    out = []
    for s, grp in hit.groupby("stem"):
        rows = int(rows_of.reindex(grp["agent"].to_numpy()).sum())
        out.append((stems[int(s)], len(grp), rows, rows / len(table)))
    res = pd.DataFrame(out, columns=["stem", "agents", "rows", "fraction"])
    return res.sort_values(["rows", "stem"], ascending=[False, True], kind="stable").reset_index(drop=True)


def bundled_overlap(table: pd.DataFrame, *, root=None) -> list[str]:
    """Stems of the bundled ETH/UCY sequences (``all/*.txt``, e.g. ``students003``) whose tracks
    appear in ``table``, detected by content (``overlap_counts``), sorted by name.

    Pass the table the matcher sees (``to_model_rate``'s): a copy of a bundled sequence at
    another rate shares only some of its positions with it at the file's own rate.
    """
    return sorted(overlap_counts(table, root=root)["stem"])
