"""Track files in every format pfmap reads, behind one entry point, ``read_tracks``. Host-side.

Formats, by ``fmt`` or by name (``.gz`` decompressed): ``text`` 4-column whitespace
``frame agent_id x y``; ``csv`` headed CSV (``.csv``; ``parsing.CSV_ALIASES``); ``ndjson``
TrajNet++ (``.ndjson``, ``.json``). Every format gets ``parsing.validate``'s checks. ``fps``:
the argument, else the ndjson scene rows', else 2.5 (noted); the walking speed it implies is
said on stderr (``rates.speed_note``)."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pandas as pd

from pfmap_jax.data.ndjson import json_kind, json_num, json_show, ndjson_rows
from pfmap_jax.data.parsing import COLUMNS, CSV_ALIASES, parse_delimited, parse_text, read_text, validate
from pfmap_jax.data.rates import DEFAULT_FPS, check_fps, check_frame_step, frame_step_of, median_speed, speed_note
from pfmap_jax.errors import DataError

FORMATS = ("text", "csv", "ndjson")
_FMT_ALIASES = {"text": "text", "txt": "text", "csv": "csv", "ndjson": "ndjson", "json": "ndjson", "trajnet": "ndjson"}


@dataclasses.dataclass(frozen=True)
class Tracks:
    """What ``read_tracks`` returns: table (frame, agent_id, x, y sorted by frame, agent_id), fps,
    frame_step, fmt, scenes (ndjson scene dicts with ``line``; [] otherwise), notes (stderr lines),
    path, fps_source ('argument', 'file' or 'default')."""

    table: pd.DataFrame
    fps: float
    frame_step: int
    fmt: str
    scenes: list = dataclasses.field(default_factory=list)
    notes: list = dataclasses.field(default_factory=list)
    path: str = ""
    fps_source: str = "default"



def format_of(path: Path, fmt) -> str:
    """The format of ``path``: ``fmt`` (an alias of one of ``FORMATS``) when given, else by extension."""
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



def _parse_csv(path, text):
    lines, line_no, raw, num, names, extra = parse_delimited(path, text, CSV_ALIASES, COLUMNS, "frame, agent_id, x, y")
    df = validate(path, raw, num, line_no, lines, names=names)
    notes = []
    if extra:
        used = ", ".join(names[c] for c in COLUMNS)
        notes.append(f"note: {path}: ignored column(s) {', '.join(extra)} (read {used})")
    return df, line_no, notes



def _parse_ndjson(path, text):
    lines, scenes, tracks, line_no = ndjson_rows(path, text, predictions=False)
    if not tracks:
        what = "only scene rows, no" if scenes else "no"
        raise DataError(
            f"{path}: empty file ({what} track rows; expected TrajNet++ ndjson rows "
            f"{{\"track\": {{\"f\", \"p\", \"x\", \"y\"}}}})"
        )
    keys = {"frame": "f", "agent_id": "p", "x": "x", "y": "y"}
    raw = {c: [t[k] for t in tracks] for c, k in keys.items()}
    num = {c: json_num(v) for c, v in raw.items()}
    df = validate(path, raw, num, line_no, lines, where="field", names=keys, show=json_show, kind=json_kind)
    return df, line_no, [], scenes



def read_tracks(path, *, fmt=None, fps=None, frame_step=None) -> Tracks:
    """Read a track file in any supported format -> ``Tracks`` (one-line ``DataError`` on a problem)."""
    path = Path(path)
    if fps is not None:
        fps = check_fps(fps)
    if frame_step is not None:
        frame_step = check_frame_step(frame_step)
    kind = format_of(path, fmt)
    text = read_text(path)
    scenes = []
    if kind == "text":
        df, line_no, notes = parse_text(path, text)
    elif kind == "csv":
        df, line_no, notes = _parse_csv(path, text)
    else:
        df, line_no, notes, scenes = _parse_ndjson(path, text)
    step, step_notes = frame_step_of(path, df, line_no, frame_step)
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
        notes.append(
            f"note: {path}: no frame rate in the file; assuming {DEFAULT_FPS:g} samples per second, the "
            f"ETH/UCY convention (one step of {step} frames = {1 / DEFAULT_FPS:g} s); pass --fps if "
            f"it was sampled at another rate"
        )
    # in every case: a wrong rate (or unit) shows as an implausible walking speed
    notes.append(speed_note(path, median_speed(df, step, fps), float(fps), int(step), source))
    table = df.sort_values(["frame", "agent_id"], kind="stable").reset_index(drop=True)
    return Tracks(table=table, fps=float(fps), frame_step=int(step), fmt=kind, scenes=scenes,
                  notes=notes, path=str(path), fps_source=source)

