"""The field checks and tokenisers every track format shares (text, headed CSV, predictions CSV).

Host-side. Each reader hands ``validate`` the fields as written and their float values;
``validate`` checks them in one order (numbers, finite, integer frames, one row per (frame,
agent)) and raises a one-line ``DataError`` naming the file and line. Clean files take the C
parser; others the line-by-line path, which names the first bad line (same values)."""
from __future__ import annotations

import csv
import gzip
import io as _io
from pathlib import Path

import numpy as np
import pandas as pd

from pfmap_jax.errors import DataError

COLUMNS = ("frame", "agent_id", "x", "y")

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


def read_text(path: Path) -> str:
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


def validate(path, raw: dict, num: dict, line_no, lines, *, where="column", names=None,
              show=repr, kind=_text_kind, ints=("frame",), unique=("frame", "agent_id")):
    """The checks every format shares; returns a DataFrame of ``num``. ``raw[c]``: fields as
    written; ``num[c]``: their floats (NaN: not a number); ``names[c]``: the file's column name."""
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


def line_count(text: str) -> int:
    return text.count("\n") + (0 if text.endswith("\n") or not text else 1)


def fast_table(text, *, sep):
    """The C parser's float table of a clean headerless file (every line a numeric, finite row),
    else None."""
    try:
        df = pd.read_csv(_io.StringIO(text), sep=sep, header=None, engine="c", dtype=np.float64)
    except (ValueError, pd.errors.ParserError, pd.errors.EmptyDataError, IndexError):
        return None
    if len(df) != line_count(text):
        return None
    vals = df.to_numpy(np.float64)
    if not np.isfinite(vals).all():
        return None
    return vals


class LazyRaw:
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
                return split_rows([line], outer._sep)[0][outer._index[col]].strip()

        return _Col()


def sep_of(head: str):
    """The delimiter of a headed file, from its header line: ',', tab, ';' or None (whitespace)."""
    return next((c for c in (",", "\t", ";") if c in head), None)


def split_rows(lines, sep):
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


def parse_delimited(path, text, aliases, required, what):
    lines = text.splitlines()
    n_head = next((n for n, ln in enumerate(lines, start=1) if ln.strip()), None)
    if n_head is None:
        raise DataError(f"{path}: empty file (expected a header line naming {what} and data rows)")
    sep = sep_of(lines[n_head - 1])
    header = split_rows([lines[n_head - 1]], sep)[0]
    found = _columns(path, n_head, header, aliases, required)
    names = {c: header[i].strip() for c, i in found.items()}
    extra = [h.strip() for i, h in enumerate(header) if i not in found.values()]
    if n_head == 1 and len(lines) > 1:
        try:  # the C parser when the file is clean (see fast_table); else the careful path below
            df = pd.read_csv(
                _io.StringIO(text), sep=sep or r"\s+", header=None, skiprows=1, names=list(range(len(header))),
                index_col=False, engine="c", skipinitialspace=True,
                dtype={i: np.float64 for i in found.values()},
                quoting=csv.QUOTE_NONE if sep is None else csv.QUOTE_MINIMAL,
            )
        except (ValueError, pd.errors.ParserError, pd.errors.EmptyDataError, IndexError):
            df = None
        if df is not None and len(df) + 1 == line_count(text) and not df.isna().to_numpy().any():
            num = {c: df[i].to_numpy(np.float64) for c, i in found.items()}
            if all(np.isfinite(v).all() for v in num.values()):
                line_no = np.arange(2, len(df) + 2)
                return None, line_no, LazyRaw(text, line_no, sep, found), num, names, extra
    numbered = [(n, ln) for n, ln in enumerate(lines, start=1) if ln.strip() and n > n_head]
    if not numbered:
        raise DataError(f"{path}: no data rows after the header on line {n_head}")
    data = split_rows([ln for _, ln in numbered], sep)
    for (n, _), row in zip(numbered, data):
        if len(row) != len(header):
            raise DataError(f"{path}:{n}: expected {len(header)} fields like the header, got {len(row)}")
    line_no = np.array([n for n, _ in numbered])
    raw = {c: [row[i].strip() for row in data] for c, i in found.items()}
    num = {c: pd.to_numeric(pd.Series(v, dtype=object), errors="coerce").to_numpy(np.float64) for c, v in raw.items()}
    return lines, line_no, raw, num, names, extra


def parse_text(path, text):
    """The 4-column ``frame agent_id x y`` rules, the one implementation behind
    ``readers.read_trajectories`` and ``formats.read_tracks``: the C parser on a clean file, else
    the careful line-by-line code, which finds the first problem. -> (DataFrame, line numbers, notes)."""
    vals = fast_table(text, sep=r"\s+") if '"' not in text else None
    if vals is not None and vals.shape[1] == 4 and len(vals) and not (vals[:, 0] % 1).any():
        num = {c: vals[:, i] for i, c in enumerate(COLUMNS)}
        line_no = np.arange(1, len(vals) + 1)
        raw = LazyRaw(text, line_no, None, {c: i for i, c in enumerate(COLUMNS)})
        return validate(path, raw, num, line_no, None), line_no, []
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
    return validate(path, raw, num, line_no, lines), line_no, []


def whole(v):
    """int64 if every value is whole, else float64."""
    v = np.asarray(v)
    if v.dtype.kind in "iu":
        return v.astype(np.int64)
    v = v.astype(np.float64)
    return v.astype(np.int64) if np.all(v % 1 == 0) else v
