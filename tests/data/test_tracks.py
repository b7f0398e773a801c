"""The track files of pfmap_jax.data (formats, parsing, ndjson, rates, writers, predictions,
overlap): formats, frame rates, writers and the bundled-overlap guard."""
import gzip
import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pfmap_jax.data.formats import Tracks, read_tracks
from pfmap_jax.data.overlap import bundled_overlap, overlap_counts
from pfmap_jax.data.predictions import read_predictions
from pfmap_jax.data.rates import to_model_rate
from pfmap_jax.data.readers import data_root, read_trajectories
from pfmap_jax.data.writers import write_ndjson, write_predictions_csv, write_predictions_ndjson
from pfmap_jax.errors import DataError

DATA = data_root()
ALL = sorted((DATA / "all").glob("*.txt"))
PARTS = sorted((DATA / "train").glob("*.txt")) + sorted((DATA / "val").glob("*.txt"))
GC = DATA.parent / "gc" / "grand_central.txt.gz"
SAMPLE = Path(__file__).parent / "trajnet_sample.ndjson"
needs_gc = pytest.mark.skipif(not GC.is_file(), reason="Grand Central copy not present")


def _rest(notes, path):
    """The notes but the median walking speed line every read ends with (checked here)."""
    assert notes and re.match(rf"(note|warning): {re.escape(str(path))}: median walking speed ", notes[-1]), notes
    return notes[:-1]


def _err(fn, *args, **kw) -> str:
    with pytest.raises(DataError) as info:
        fn(*args, **kw)
    msg = str(info.value)
    assert "\n" not in msg and "Traceback" not in msg
    return msg


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.fixture(scope="module")
def zara01():
    return read_trajectories(DATA / "all" / "crowds_zara01.txt")


@pytest.fixture(scope="module")
def gc():
    return read_tracks(GC, fps=1.25)


# ----------------------------------------------------------------------------------- text


@pytest.mark.parametrize("path", ALL + PARTS, ids=lambda p: f"{p.parent.name}/{p.stem}")
def test_text_reads_like_read_trajectories(path):
    tr = read_tracks(path)
    pd.testing.assert_frame_equal(tr.table, read_trajectories(path), check_exact=True)
    # both share parsing.parse_text: check the values against an independent parser too
    ref = np.loadtxt(path)
    ref = ref[np.lexsort((ref[:, 1], ref[:, 0]))]
    np.testing.assert_array_equal(tr.table[["frame", "agent_id", "x", "y"]].to_numpy(np.float64), ref)
    assert (tr.fmt, tr.fps, tr.frame_step, tr.fps_source, tr.scenes) == ("text", 2.5, 10, "default", [])
    notes = _rest(tr.notes, path)
    assert len(notes) == 1 and notes[0].startswith(f"note: {path}: no frame rate in the file; assuming 2.5")


TEXT_BAD = {
    "empty": "",
    "blank": "\n  \n\n",
    "fields": "0 1 2.0 3.0\n10 1 2.5\n",
    "non_numeric": "0 1 2.0 3.0\n10 1 abc 3.0\n",
    "nan": "0 1 2.0 3.0\n\n10 1 2.5 nan\n",
    "inf": "0 1 2.0 3.0\n10 1 inf 3.0\n",
    "fraction": "0 1 2.0 3.0\n10.5 1 2.5 3.0\n",
    "duplicate": "0 1 2.0 3.0\n10 1 2.5 3.0\n10 1 2.6 3.0\n",
    "quoted_number": '0 1 2.0 3.0\n10 1 "2.5" 3.0\n10 1 2.5 3.0\n',
}
TEXT_MSG = {
    "empty": "{p}: empty file (expected lines 'frame agent_id x y')",
    "blank": "{p}: empty file (expected lines 'frame agent_id x y')",
    "fields": "{p}:2: expected 4 fields 'frame agent_id x y', got 3",
    "non_numeric": "{p}:2: non-numeric value 'abc' in column x",
    "nan": "{p}:3: NaN value 'nan' in column y",
    "inf": "{p}:2: infinite value in line '10 1 inf 3.0'",
    "fraction": "{p}:2: frame number '10.5' is not an integer",
    "duplicate": "{p}:3: duplicate row for frame 10 agent 1",
    "quoted_number": "{p}:3: duplicate row for frame 10 agent 1",
}


@pytest.mark.parametrize("case", sorted(TEXT_BAD))
def test_text_errors_are_todays(tmp_path, case):
    p = _write(tmp_path, "t.txt", TEXT_BAD[case])
    msg = _err(read_tracks, p)
    assert msg == TEXT_MSG[case].format(p=p)
    assert msg == _err(read_trajectories, p)  # message for message as io.read_trajectories


def test_missing_and_unreadable_files(tmp_path):
    assert _err(read_tracks, tmp_path / "none.txt") == f"{tmp_path / 'none.txt'}: no such file"
    bad = tmp_path / "bad.txt.gz"
    bad.write_bytes(b"not gzip at all")
    assert _err(read_tracks, bad) == f"{bad}: cannot read (BadGzipFile)"
    latin = tmp_path / "latin.txt"
    latin.write_bytes(b"0 1 2.0 3.0 \xe9\n")
    assert _err(read_tracks, latin) == f"{latin}: cannot read (UnicodeDecodeError)"


def test_format_choice_and_gzip(tmp_path, zara01):
    src = DATA / "all" / "crowds_zara01.txt"
    gz = tmp_path / "z.txt.gz"
    gz.write_bytes(gzip.compress(src.read_bytes()))
    pd.testing.assert_frame_equal(read_tracks(gz).table, zara01, check_exact=True)
    odd = tmp_path / "z.dat"
    odd.write_text(src.read_text())
    assert read_tracks(odd).fmt == "text"
    assert read_tracks(odd, fmt="txt").fmt == "text"
    nd = tmp_path / "z.ndjson.gz"
    write_ndjson(nd, zara01)
    assert read_tracks(nd).fmt == "ndjson"
    js = tmp_path / "z.json"
    write_ndjson(js, zara01)
    assert read_tracks(js).fmt == "ndjson" and read_tracks(js, fmt="trajnet").fmt == "ndjson"
    assert _err(read_tracks, js, fmt="xml") == "unknown format 'xml'; choose from text, csv, ndjson"
    # fmt wins over the extension
    assert _err(read_tracks, js, fmt="text").startswith(f"{js}:1: expected 4 fields")


# ------------------------------------------------------------------------------------ csv


def test_csv_aliases_and_ignored_columns(tmp_path, zara01):
    sub = zara01.iloc[:300]
    for header, sep in (("Frame_ID,ped_id,pos_x,pos_y,vx", ","), ("f;Track_ID;X;Y;vx", ";"),
                        ("frame\tid\tx_m\ty_m\tvx", "\t"), ("frame person_id px py vx", " ")):
        body = "\n".join(sep.join(f"{v!r}" if i > 1 else f"{v:g}" for i, v in enumerate(r)) + f"{sep}0.5"
                         for r in sub.itertuples(index=False, name=None))
        p = _write(tmp_path, "t.csv", header + "\n" + body + "\n")
        tr = read_tracks(p)
        pd.testing.assert_frame_equal(tr.table, sub.reset_index(drop=True), check_exact=True)
        assert tr.fmt == "csv" and tr.fps == 2.5 and tr.frame_step == 10
        assert tr.notes[0] == f"note: {p}: ignored column(s) vx (read {', '.join(header.split(sep)[:4])})"
        assert tr.notes[1].startswith(f"note: {p}: no frame rate in the file; assuming 2.5 samples per second")


def test_csv_careful_path_gives_the_same_table(tmp_path, zara01):
    """Quotes and a blank line send a CSV down the careful path; the table is the same."""
    sub = zara01.iloc[:50]
    rows = [f'{f},"{a:g}",{x!r},{y!r}' for f, a, x, y in sub.itertuples(index=False, name=None)]
    p = _write(tmp_path, "q.csv", '\n"frame","agent_id","x","y"\n' + "\n".join(rows[:20]) + "\n\n" + "\n".join(rows[20:]))
    pd.testing.assert_frame_equal(read_tracks(p).table, sub.reset_index(drop=True), check_exact=True)


CSV_BAD = {
    "missing": ("frame,x,y\n0,1,2\n", "{p}:1: no agent_id column in the header (frame, x, y); expected columns frame, "
                "agent_id, x, y (names accepted, case-insensitive, agent_id: agent_id/agentid/agent/id/ped_id)"),
    "missing2": ("t,id,lon,lat\n0,1,2,3\n", "{p}:1: no frame, x, y column in the header (t, id, lon, lat) (a time "
                 "column in seconds is not a frame number: convert it to frames and pass --fps); expected columns "
                 "frame, agent_id, x, y (names accepted, case-insensitive, frame: frame/frame_id/frameid/frame_number/"
                 "frame_num; x: x/pos_x/x_m/px/position_x; y: y/pos_y/y_m/py/position_y)"),
    "ambiguous": ("frame,id,track_id,x,y\n0,1,1,2,3\n",
                  "{p}:1: columns id and track_id both name the agent_id column; rename or drop one"),
    "empty": ("\n\n", "{p}: empty file (expected a header line naming frame, agent_id, x, y and data rows)"),
    "header_only": ("frame,agent_id,x,y\n\n", "{p}: no data rows after the header on line 1"),
    "fields": ("frame,agent_id,x,y\n0,1,2,3\n10,1,2\n", "{p}:3: expected 4 fields like the header, got 3"),
    "non_numeric": ("frame,agent_id,pos_x,y\n0,1,2,3\n10,1,two,3\n", "{p}:3: non-numeric value 'two' in column pos_x"),
    "empty_field": ("frame,agent_id,x,y\n0,1,2,3\n10,1,,3\n", "{p}:3: empty value '' in column x"),
    "nan": ("frame,agent_id,x,y\n0,1,2,3\n10,1,2,NaN\n", "{p}:3: NaN value 'NaN' in column y"),
    "inf": ("frame,agent_id,x,y\n0,1,2,3\n10,1,-inf,3\n", "{p}:3: infinite value in line '10,1,-inf,3'"),
    "fraction": ("frame,agent_id,x,y\n0,1,2,3\n2.5,1,2,3\n", "{p}:3: frame number '2.5' is not an integer"),
    "duplicate": ("Frame,ID,x,y\n0,1,2,3\n0,1.0,2,4\n", "{p}:3: duplicate row for frame 0 agent 1"),
}


@pytest.mark.parametrize("case", sorted(CSV_BAD))
def test_csv_errors(tmp_path, case):
    text, expected = CSV_BAD[case]
    p = _write(tmp_path, "t.csv", text)
    assert _err(read_tracks, p) == expected.format(p=p)


# --------------------------------------------------------------------------------- ndjson


def test_ndjson_sample_file():
    tr = read_tracks(SAMPLE)
    assert (tr.fmt, tr.fps, tr.fps_source, tr.frame_step, _rest(tr.notes, SAMPLE)) == ("ndjson", 2.5, "file", 10, [])
    assert tr.table["frame"].dtype == np.int64 and tr.table["agent_id"].dtype == np.float64
    assert tr.table.shape == (7, 4) and list(tr.table["frame"]) == [100, 100, 110, 110, 120, 120, 130]
    assert [(s["id"], s["p"], s["s"], s["e"], s["fps"], s["tag"]) for s in tr.scenes] == [
        (0, 3, 100, 180, 2.5, [2, []]), (1, 4, 110, 190, 2.5, [3, [1, 2]])]


def _nd(*rows):
    return "\n".join(r if isinstance(r, str) else json.dumps(r) for r in rows) + "\n"


SC = {"scene": {"id": 0, "p": 1, "s": 0, "e": 10, "fps": 2.5, "tag": 1}}
TR = {"track": {"f": 0, "p": 1, "x": 1.0, "y": 2.0}}
TR2 = {"track": {"f": 10, "p": 1, "x": 1.5, "y": 2.0}}


def _track(**kw):
    row = dict(TR2["track"])
    row.update(kw)
    return {"track": row}


ND_BAD = {
    "not_json": (_nd(SC, TR, "{track: 1}"), "{p}:3: not a JSON row (Expecting property name enclosed in double quotes); "
                 'expected {{"scene": {{...}}}} or {{"track": {{...}}}}'),
    "not_object": (_nd(TR, "[1, 2]"), '{p}:2: expected one {{"scene": {{...}}}} or {{"track": {{...}}}} object per line'),
    "other_row": (_nd(TR, {"meta": 1}), '{p}:2: expected one {{"scene": {{...}}}} or {{"track": {{...}}}} object per line'),
    "both": (_nd({"scene": SC["scene"], "track": TR["track"]}),
             '{p}:1: expected one {{"scene": {{...}}}} or {{"track": {{...}}}} object per line'),
    "track_keys": (_nd(TR, {"track": {"f": 1, "x": 1.0}}), "{p}:2: track row without p, y (expected keys f, p, x, y)"),
    "scene_keys": (_nd({"scene": {"id": 0, "p": 1}}, TR), "{p}:1: scene row without s, e (expected keys id, p, s, e, fps, tag)"),
    "scene_value": (_nd({"scene": {"id": 0, "p": 1, "s": "a", "e": 2}}, TR), '{p}:1: scene s must be a number, got "a"'),
    "scene_fps": (_nd({"scene": {"id": 0, "p": 1, "s": 0, "e": 2, "fps": 0}}, TR),
                  "{p}:1: scene fps must be a positive number of samples per second, got 0"),
    "scene_dup": (_nd(SC, TR, SC), "{p}:3: duplicate scene id 0 (first on line 1)"),
    "mixed_fps": (_nd(SC, {"scene": {"id": 1, "p": 1, "s": 0, "e": 2, "fps": 25}}, TR),
                  "{p}:2: scene 1 has fps 25 but scene 0 (line 1) has 2.5; a file has one rate: pass --fps to choose it"),
    "prediction": (_nd(TR, _track(prediction_number=0, scene_id=0)),
                   "{p}:2: a prediction row (it has prediction_number); this is a predictions file: score it with --pred, not as tracks"),
    "non_numeric": (_nd(TR, _track(x="1.5")), '{p}:2: non-numeric value "1.5" in field x'),
    "null": (_nd(TR, _track(p=None)), "{p}:2: non-numeric value null in field p"),
    "nan": (_nd(TR, '{"track": {"f": 10, "p": 1, "x": NaN, "y": 2}}'), "{p}:2: NaN value NaN in field x"),
    "inf": (_nd(TR, '{"track": {"f": 10, "p": 1, "x": 1, "y": -Infinity}}'),
            "{p}:2: infinite value in line '{{\"track\": {{\"f\": 10, \"p\": 1, \"x\": 1, \"y\": -Infinity}}}}'"),
    "fraction": (_nd(TR, _track(f=10.5)), "{p}:2: frame number 10.5 is not an integer"),
    "duplicate": (_nd(TR, TR2, _track(x=9.0)), "{p}:3: duplicate row for frame 10 agent 1"),
    "empty": ("\n", '{p}: empty file (no track rows; expected TrajNet++ ndjson rows {{"track": {{"f", "p", "x", "y"}}}})'),
    "scenes_only": (_nd(SC), '{p}: empty file (only scene rows, no track rows; expected TrajNet++ ndjson rows '
                    '{{"track": {{"f", "p", "x", "y"}}}})'),
}


@pytest.mark.parametrize("case", sorted(ND_BAD))
def test_ndjson_errors(tmp_path, case):
    text, expected = ND_BAD[case]
    p = _write(tmp_path, "t.ndjson", text)
    assert _err(read_tracks, p) == expected.format(p=p)


# ---------------------------------------------------------------------------- frame rates


def test_fps_rules(tmp_path):
    p = _write(tmp_path, "t.ndjson", _nd(SC, TR, TR2))
    tr = read_tracks(p)
    assert (tr.fps, tr.fps_source, _rest(tr.notes, p)) == (2.5, "file", [])
    tr = read_tracks(p, fps="10")
    assert (tr.fps, tr.fps_source) == (10.0, "argument")
    assert _rest(tr.notes, p) == [f"note: {p}: --fps 10 overrides the fps 2.5 of the file's scene rows"]
    assert _rest(read_tracks(p, fps=2.5).notes, p) == []
    # explicit fps wins over disagreeing scene rows too
    mixed = _write(tmp_path, "m.ndjson", _nd(SC, {"scene": {"id": 1, "p": 1, "s": 0, "e": 2, "fps": 25}}, TR, TR2))
    assert _rest(read_tracks(mixed, fps=5).notes, mixed) == [
        f"note: {mixed}: --fps 5 overrides the fps 2.5, 25 of the file's scene rows"]
    # ndjson without scene rows, or with scene rows without fps (older TrajNet): 2.5 with a note
    for rows in ((TR, TR2), ({"scene": {"id": 0, "p": 1, "s": 0, "e": 10}}, TR, TR2)):
        q = _write(tmp_path, "n.ndjson", _nd(*rows))
        tr = read_tracks(q)
        assert (tr.fps, tr.fps_source) == (2.5, "default")
        assert tr.notes == [
            f"note: {q}: no frame rate in the file; assuming 2.5 samples per second, the ETH/UCY convention (one "
            f"step of 10 frames = 0.4 s); pass --fps if it was sampled at another rate",
            f"note: {q}: median walking speed 1.25 m/s at 2.5 samples per second (the default; one step of 10 frames "
            f"= 0.4 s)",
        ]


@pytest.mark.parametrize("bad", [0, -2.5, float("nan"), float("inf"), "abc", "", True, [2.5]])
def test_bad_fps(tmp_path, bad):
    p = _write(tmp_path, "t.txt", "0 1 2.0 3.0\n")
    assert _err(read_tracks, p, fps=bad) == (
        f"--fps must be a positive number of samples per second (e.g. --fps 2.5 for ETH/UCY, --fps 10 for a 10 Hz "
        f"file), got {bad!r}"
    )


def test_frame_step_definition(tmp_path):
    # two agents at the same rate, annotated at offset frames: the step is 10, not 5
    p = _write(tmp_path, "t.txt", "0 1 0 0\n5 2 0 1\n10 1 1 0\n15 2 1 1\n20 1 2 0\n25 2 2 1\n")
    assert read_tracks(p).frame_step == 10
    # gaps are multiples of the step
    assert read_tracks(_write(tmp_path, "g.txt", "0 1 0 0\n10 1 1 0\n40 1 4 0\n")).frame_step == 10
    # nobody seen twice: the smallest difference between frame numbers, with a note
    tr = read_tracks(_write(tmp_path, "o.txt", "0 1 0 0\n6 2 0 0\n20 3 0 0\n"))
    assert tr.frame_step == 6
    assert tr.notes[0] == (f"note: {tmp_path / 'o.txt'}: no agent is seen twice; the frame step is taken as 6 "
                           "(the smallest difference between frame numbers)")
    tr = read_tracks(_write(tmp_path, "one.txt", "7 1 0 0\n7 2 0 0\n"))
    assert tr.frame_step == 1 and "(one frame only)" in tr.notes[0]


def test_frame_step_must_divide(tmp_path):
    p = _write(tmp_path, "t.txt", "0 1 0 0\n10 1 1 0\n0 2 0 1\n10 2 1 1\n25 2 2 1\n")
    assert _err(read_tracks, p) == (
        f"{p}:5: agent 2 goes from frame 10 to 25 (15 frames), not a multiple of the frame step 10 (the most "
        f"common frame difference inside a track, 2 of 3); a row off the file's frame grid, or tracks at mixed "
        f"sampling rates: fix or drop the row, resample the file to one rate, or pass --frame-step 5 with the --fps "
        f"of that step"
    )
    tr = read_tracks(p, frame_step=5, fps=5)
    assert tr.frame_step == 5
    assert _err(read_tracks, p, frame_step=4) == (
        f"{p}:2: agent 1 goes from frame 0 to 10 (10 frames), the frame step 4 given does not divide it; pass a step "
        f"that divides every frame difference inside a track (their greatest common divisor is 5)"
    )
    for bad in (0, 2.5, "x", -1, True):
        assert _err(read_tracks, p, frame_step=bad) == f"--frame-step must be a positive whole number of frames, got {bad!r}"


def _upsample_10hz(df):
    """A 10 Hz copy of a 2.5 Hz table (frame step 10): frames f -> 0.4 f + j, linear inside each track."""
    s = df.sort_values(["agent_id", "frame"], kind="stable")
    f, a = s["frame"].to_numpy(), s["agent_id"].to_numpy()
    xy = s[["x", "y"]].to_numpy()
    rows = [np.column_stack([f * 4 // 10, a, xy])]
    nxt = (a[1:] == a[:-1]) & (np.diff(f) == 10)
    i = np.flatnonzero(nxt)
    for j in (1, 2, 3):
        w = j / 4
        rows.append(np.column_stack([f[i] * 4 // 10 + j, a[i], xy[i] + w * (xy[i + 1] - xy[i])]))
    out = pd.DataFrame(np.concatenate(rows), columns=["frame", "agent_id", "x", "y"])
    out["frame"] = out["frame"].astype(np.int64)
    return out.sort_values(["frame", "agent_id"], kind="stable").reset_index(drop=True)


def _write_text(path, df):
    np.savetxt(path, df[["frame", "agent_id", "x", "y"]].to_numpy(), fmt=["%d", "%.1f", "%.17g", "%.17g"], delimiter="\t")
    return path


def test_10hz_resampled_equals_the_2p5hz_track(tmp_path, zara01):
    """Required: a 10 Hz file read with fps=10 and resampled is the 2.5 Hz original, to 1e-6 m."""
    fast = _write_text(tmp_path / "z10.txt", _upsample_10hz(zara01))
    tr = read_tracks(fast, fps=10)
    assert (tr.fps, tr.frame_step) == (10.0, 1)
    table, info = to_model_rate(tr)
    assert info.resampled and (info.model_step, info.frame_scale, info.table_step, info.origin) == (4, 1, 4, 0)
    expect = zara01.assign(frame=zara01["frame"] * 4 // 10)
    pd.testing.assert_frame_equal(table[["frame", "agent_id"]], expect[["frame", "agent_id"]])
    assert np.abs(table[["x", "y"]].to_numpy() - expect[["x", "y"]].to_numpy()).max() < 1e-6
    assert info.notes == [
        f"note: {fast}: resampled from 10 to 2.5 samples per second (0.4 s = 4 frames of the file) by linear "
        f"interpolation inside each agent's observed span, never extrapolated: {len(tr.table)} rows -> {len(zara01)}"
    ]
    # the windows a model sees are the same (frames in each file's own numbering)
    from pfmap_jax import WindowConfig, windows_from_frame

    part = expect["frame"] < 1200
    b10 = windows_from_frame(table[part.to_numpy()], WindowConfig(), future=False)
    b25 = windows_from_frame(zara01[part.to_numpy()], WindowConfig(), future=False)
    np.testing.assert_allclose(b10.obs, b25.obs, atol=1e-6)
    np.testing.assert_allclose(b10.nbr, b25.nbr, atol=1e-6)
    np.testing.assert_array_equal(b10.agent_id, b25.agent_id)
    np.testing.assert_array_equal(info.file_frame(b10.start_frame), b25.start_frame * 4 // 10)


def _walkers(extra=""):
    """Two agents at 1 m/s, frame step 10 (0.4 s), frames 0..190; ``extra`` rows appended."""
    return "".join(f"{10 * t} {a} {0.4 * t:.1f} {a}.0\n" for t in range(20) for a in (1, 2)) + extra


def test_one_off_grid_row_is_a_one_line_error_not_a_new_time_base(tmp_path, capsys):
    """One extra row at frame 25 for agent 2 in a file at step 10 used to make the step 5 for the
    whole file (constant velocity then predicted at twice the speed, exit 0): now a one-line
    error names the agent and the frames, in read_tracks and through pfmap predict (exit 2)."""
    p = _write(tmp_path, "off.txt", _walkers("25 2 1.0 2.0\n"))
    msg = _err(read_tracks, p)
    assert re.match(rf"{re.escape(str(p))}:\d+: agent 2 goes from frame (20 to 25|25 to 30) \(5 frames\), not a "
                    rf"multiple of the frame step 10 \(the most common frame difference inside a track, 37 of 39\)", msg)
    assert "--frame-step 5" in msg  # what to pass when the file really is at that step
    from pfmap_jax.cli import main

    with pytest.raises(SystemExit) as code:
        main(["predict", "--input", str(p), "--method", "cvm", "--out", str(tmp_path / "pred.csv")])
    err = capsys.readouterr().err.strip()
    assert code.value.code == 2 and err.startswith("error:") and "\n" not in err and "agent 2" in err
    assert not (tmp_path / "pred.csv").exists()
    assert read_tracks(p, frame_step=5).frame_step == 5  # asked for: the finer step, as before


def test_a_track_with_a_gap_keeps_the_step_and_is_split_at_the_gap(tmp_path):
    """A genuine gap (agent 2 unseen at frames 50..80: a 50-frame difference) keeps the step 10 and
    the time base: the table is unchanged (no resampling), no window spans the gap, and constant
    velocity predicts agent 2 at its own 1 m/s (0.4 m per 0.4 s step) after it."""
    rows = [ln for ln in _walkers().splitlines(True) if not (ln.split()[1] == "2" and 50 <= int(ln.split()[0]) <= 80)]
    p = _write(tmp_path, "gap.txt", "".join(rows))
    tr = read_tracks(p)
    assert tr.frame_step == 10 and _rest(tr.notes, p)[0].startswith(f"note: {p}: no frame rate")
    table, info = to_model_rate(tr)
    assert not info.resampled and len(table) == len(rows)
    from pfmap_jax import WindowConfig, windows_from_frame
    from pfmap_jax.methods import Context, make

    b = windows_from_frame(table, WindowConfig(), future=False)
    two = b.agent_id == 2
    assert sorted(b.start_frame[two].tolist()) == [90, 100, 110, 120]  # 8 frames after the gap; none across it
    pred = make("cvm", Context(window=WindowConfig()))(b)
    np.testing.assert_allclose(np.linalg.norm(np.diff(pred[two], axis=1), axis=-1), 0.4, atol=1e-5)


def test_median_walking_speed_is_said_for_every_rate_and_wrong_rates_warned(tmp_path, zara01):
    """The implied median walking speed is on stderr whatever the rate's source (default, --fps,
    the file's scene rows); outside 0.3-2.5 m/s it is a warning that names the rate that would
    make it plausible: --fps 10 on a 2.5 Hz file (4.61 m/s) names 2.5, the default 2.5 on a 10 Hz
    file (0.29 m/s) names 10."""
    z = _write_text(tmp_path / "z.txt", zara01)
    speed = "median walking speed 1.15 m/s at 2.5 samples per second"
    assert read_tracks(z).notes[-1] == f"note: {z}: {speed} (the default; one step of 10 frames = 0.4 s)"
    assert read_tracks(z, fps=2.5).notes == [f"note: {z}: {speed} (--fps; one step of 10 frames = 0.4 s)"]
    assert read_tracks(z, fps=10).notes == [
        f"warning: {z}: median walking speed 4.61 m/s at 10 samples per second (--fps; one step of 10 frames = 0.1 s) "
        f"is implausible for pedestrians (0.3-2.5 m/s); at --fps 2.5 it would be 1.15 m/s (or are the positions not "
        f"in metres?)"]
    nd = tmp_path / "z.ndjson"
    write_ndjson(nd, read_tracks(z))
    assert read_tracks(nd).notes == [f"note: {nd}: {speed} (the file's scene rows; one step of 10 frames = 0.4 s)"]
    fast = _write_text(tmp_path / "z10.txt", _upsample_10hz(zara01))
    warn = read_tracks(fast).notes[-1]
    assert warn.startswith(f"warning: {fast}: median walking speed 0.29 m/s at 2.5 samples per second (the default")
    assert "at --fps 10 it would be 1.15 m/s" in warn
    cm = _write_text(tmp_path / "cm.txt", zara01.assign(x=zara01["x"] * 100, y=zara01["y"] * 100))
    assert "not in metres" in read_tracks(cm).notes[-1]


def test_1p25hz_resampled_inside_spans(tmp_path, zara01):
    """A 1.25 Hz file (Grand Central's rate, frame step 20) resampled to 2.5 Hz."""
    slow = zara01[zara01["frame"] % 20 == 0].reset_index(drop=True)
    p = _write_text(tmp_path / "z125.txt", slow)
    tr = read_tracks(p, fps=1.25)
    assert tr.frame_step == 20
    table, info = to_model_rate(tr)
    assert (info.model_step, info.frame_scale, info.resampled) == (10, 1, True)
    # every source sample is kept exactly; new samples are the midpoints of their neighbours
    kept = table.merge(slow, on=["frame", "agent_id"], suffixes=("", "_src"))
    assert len(kept) == len(slow) and (kept["x"] == kept["x_src"]).all() and (kept["y"] == kept["y_src"]).all()
    mid = table[table["frame"] % 20 == 10]
    before = mid.assign(frame=mid["frame"] - 10).merge(slow, on=["frame", "agent_id"])
    after = mid.assign(frame=mid["frame"] + 10).merge(slow, on=["frame", "agent_id"])
    assert len(before) == len(after) == len(mid)
    np.testing.assert_allclose(mid["x"].to_numpy(), (before["x_y"].to_numpy() + after["x_y"].to_numpy()) / 2, atol=1e-12)
    # never extrapolated: each agent stays inside its observed span
    span = slow.groupby("agent_id")["frame"].agg(["min", "max"])
    got = table.groupby("agent_id")["frame"].agg(["min", "max"])
    pd.testing.assert_frame_equal(got, span)
    assert len(table) == len(slow) * 2 - slow["agent_id"].nunique()


def test_gaps_are_never_interpolated_across(tmp_path):
    # agent 1 at 1.25 Hz (step 20) with a gap 40 -> 100; agent 2 seen once, off the 0.4 s grid
    p = _write(tmp_path, "g.txt", "0 1 0 0\n20 1 2 0\n40 1 4 0\n100 1 10 0\n120 1 12 0\n45 2 5 5\n")
    tr = read_tracks(p, fps=1.25)
    table, info = to_model_rate(tr)
    assert list(table["frame"]) == [0, 10, 20, 30, 40, 100, 110, 120]
    np.testing.assert_allclose(table["x"], [0, 1, 2, 3, 4, 10, 11, 12])
    assert info.notes[0].endswith(
        "never extrapolated: 6 rows -> 8; 1 gap(s) inside tracks (frame differences above 20) kept, never "
        "interpolated across; 1 of 2 agents have no sample on the 0.4 s grid and are left out"
    )


def test_fractional_model_step_scales_frames(tmp_path):
    # 1.25 Hz with frame step 1: 0.4 s is half a frame of the file
    p = _write(tmp_path, "h.txt", "3 1 0 0\n4 1 1 0\n5 1 2 2\n")
    table, info = to_model_rate(read_tracks(p, fps=1.25))
    assert (info.frame_scale, info.table_step, info.model_step, info.origin) == (2, 1, 0.5, 3)
    assert list(table["frame"]) == [6, 7, 8, 9, 10] and table["frame"].dtype == np.int64
    np.testing.assert_allclose(table[["x", "y"]].to_numpy(), [[0, 0], [0.5, 0], [1, 0], [1.5, 1], [2, 2]])
    np.testing.assert_array_equal(info.file_frame(table["frame"]), [3, 3.5, 4, 4.5, 5])
    assert info.notes[0].endswith("; frame numbers are the file's times 2 (file frame = frame / 2)")
    # the writers give fractional frames in the file's numbering
    out = tmp_path / "pred.csv"
    write_predictions_csv(out, np.zeros((1, 3, 2)), [1], [3.0], [5.0], info.model_step)
    assert list(read_predictions(out)["frame"]) == [5.5, 6.0, 6.5]


def test_model_rate_identity_and_phase(tmp_path, zara01):
    tr = read_tracks(DATA / "all" / "crowds_zara01.txt")
    table, info = to_model_rate(tr)
    assert not info.resampled and info.notes == [] and info.model_step == 10
    pd.testing.assert_frame_equal(table, zara01, check_exact=True)
    # 2.5 Hz, but agent 2 annotated 5 frames off the grid: put onto it
    p = _write(tmp_path, "ph.txt", "0 1 0 0\n10 1 1 0\n20 1 2 0\n5 2 0 0\n15 2 1 0\n25 2 2 0\n")
    table, info = to_model_rate(read_tracks(p))
    assert info.resampled and list(table["frame"]) == [0, 10, 10, 20, 20]
    np.testing.assert_allclose(table[table["agent_id"] == 2]["x"], [0.5, 1.5])
    assert info.notes == [
        f"note: {p}: some tracks are annotated between the 0.4 s steps counted from the first frame 0; all are "
        f"put onto those steps by linear interpolation inside each agent's observed span, never extrapolated: 6 rows -> 5"
    ]


def test_model_rate_limits(tmp_path):
    p = _write(tmp_path, "t.txt", "0 1 0 0\n1 1 1 0\n")
    assert _err(to_model_rate, read_tracks(p, fps=0.001)) == (
        "--fps 0.001 with a frame step of 1 makes 0.4 s 0.0004 frames of the file, too small to resample; pass the "
        "fps of the annotations (samples per second)"
    )
    big = _write(tmp_path, "b.txt", f"{2**53 - 2} 1 0 0\n{2**53 - 1} 1 1 0\n")
    assert _err(to_model_rate, read_tracks(big, fps=0.0025)) == (
        f"{big}: frame numbers up to {2**53 - 1} are too large to resample at 0.0025 fps")
    huge = _write(tmp_path, "h.txt", f"0 1 0 0\n{2**61} 1 1 0\n")
    assert _err(read_tracks, huge) == f"{huge}:2: frame number '{2**61}' is too large (at most 2**53 = {2**53})"
    # timestamps as frame numbers (milliseconds, 10 Hz): fine at a whole model step
    ms = _write(tmp_path, "ms.txt", "".join(f"{1_700_000_000_000 + 100 * i} 1 {i * 0.1} 0\n" for i in range(9)))
    table, info = to_model_rate(read_tracks(ms, fps=10))
    assert info.model_step == 400 and list(table["frame"] - 1_700_000_000_000) == [0, 400, 800]


@needs_gc
def test_grand_central_at_1p25hz(gc):
    assert (gc.fps, gc.frame_step, gc.fmt) == (1.25, 20, "text")
    assert gc.notes == [f"note: {gc.path}: median walking speed 1.12 m/s at 1.25 samples per second (--fps; one step "
                        f"of 20 frames = 0.8 s)"]
    table, info = to_model_rate(gc)
    assert (info.model_step, info.frame_scale) == (10, 1)
    assert not (table["frame"] % 10).any()
    span = gc.table.groupby("agent_id")["frame"].agg(["min", "max"])
    got = table.groupby("agent_id")["frame"].agg(["min", "max"])
    pd.testing.assert_frame_equal(got, span)  # README: tracks are split at gaps, so every span is gap-free


# -------------------------------------------------------------------------------- writers


@pytest.mark.parametrize("path", ALL, ids=lambda p: p.stem)
def test_ndjson_round_trip(tmp_path, path):
    """Required: a bundled text file written as ndjson reads back as the identical table."""
    text = read_tracks(path)
    out = tmp_path / f"{path.stem}.ndjson"
    assert write_ndjson(out, text) == len(text.table)
    back = read_tracks(out)
    pd.testing.assert_frame_equal(back.table, text.table, check_exact=True)
    assert (back.fps, back.fps_source, back.frame_step, _rest(back.notes, out)) == (2.5, "file", 10, [])
    assert len(back.scenes) == text.table["agent_id"].nunique()
    first = json.loads(out.read_text().splitlines()[0])["scene"]
    assert set(first) == {"id", "p", "s", "e", "fps", "tag"} and first["tag"] == 0


def test_ndjson_round_trip_keeps_scenes_and_rate(tmp_path):
    src = read_tracks(SAMPLE)
    out = tmp_path / "s.ndjson"
    write_ndjson(out, src)
    back = read_tracks(out)
    pd.testing.assert_frame_equal(back.table, src.table, check_exact=True)
    strip = [{k: v for k, v in s.items() if k != "line"} for s in back.scenes]
    assert strip == [{k: v for k, v in s.items() if k != "line"} for s in src.scenes]
    write_ndjson(out, src.table, fps=10)
    assert read_tracks(out).fps == 10.0


def _preds(B=3, k=1, p=4, seed=0):
    rng = np.random.default_rng(seed)
    shape = (B, p, 2) if k == 1 else (B, k, p, 2)
    return rng.normal(size=shape) * 5


def test_write_predictions_csv(tmp_path):
    pred = _preds()
    out = tmp_path / "pred.csv"
    assert write_predictions_csv(out, pred, [4.0, 7.0, 9.0], [0, 10, 20], [70, 80, 90], 10) == 12
    raw = pd.read_csv(out)
    assert list(raw.columns) == ["agent_id", "start_frame", "frame", "step", "x", "y"]
    assert list(raw["frame"][:4]) == [80, 90, 100, 110] and list(raw["agent_id"][:5]) == [4, 4, 4, 4, 7]
    assert out.read_text().splitlines()[1].startswith("4,0,80,1,")
    back = read_predictions(out)
    assert list(back.columns) == ["agent_id", "start_frame", "sample", "step", "frame", "x", "y"]
    np.testing.assert_allclose(back[["x", "y"]].to_numpy(), pred.reshape(-1, 2), atol=5e-5)
    assert (back["sample"] == 0).all() and back["frame"].dtype == np.int64
    # k samples: a sample column, (b, sample, step) order
    pred = _preds(B=2, k=3, p=2)
    write_predictions_csv(out, pred, [1, 2], [0, 0], [70, 70], 10, decimals=None)
    raw = pd.read_csv(out)
    assert list(raw.columns) == ["agent_id", "start_frame", "sample", "frame", "step", "x", "y"]
    assert list(raw["sample"]) == [0, 0, 1, 1, 2, 2] * 2
    back = read_predictions(out)
    np.testing.assert_array_equal(back[["x", "y"]].to_numpy(), pred.reshape(-1, 2))


def test_write_predictions_ndjson_reads_back_like_the_csv(tmp_path):
    pred = _preds(B=2, k=3, p=4, seed=1)
    args = (pred, [5.0, 6.0], [100, 130], [170, 200], 10)
    write_predictions_csv(tmp_path / "p.csv", *args, decimals=None)
    assert write_predictions_ndjson(tmp_path / "p.ndjson", *args) == 24
    lines = [json.loads(ln) for ln in (tmp_path / "p.ndjson").read_text().splitlines()]
    assert lines[0] == {"scene": {"id": 0, "p": 5, "s": 100, "e": 210, "fps": 2.5, "tag": 0}}
    assert lines[1]["track"] == {"f": 180, "p": 5, "x": pred[0, 0, 0, 0], "y": pred[0, 0, 0, 1],
                                 "prediction_number": 0, "scene_id": 0}
    assert [ln["track"]["prediction_number"] for ln in lines[1:13]] == [0] * 4 + [1] * 4 + [2] * 4
    assert "scene" in lines[13] and lines[13]["scene"]["id"] == 1
    nd = read_predictions(tmp_path / "p.ndjson")
    assert list(nd["scene_id"]) == [0] * 12 + [1] * 12
    pd.testing.assert_frame_equal(nd.drop(columns="scene_id"), read_predictions(tmp_path / "p.csv"), check_exact=True)


def test_read_predictions_legacy_csv(tmp_path):
    """Today's pred.csv (agent_id, start_frame, step, x, y): no frame column -> NaN frames, sample 0."""
    p = _write(tmp_path, "old.csv", "agent_id,start_frame,step,x,y\n1.0,0,1,1.5,2.5\n1.0,0,2,2.0,3.0\n")
    df = read_predictions(p)
    assert list(df["step"]) == [1, 2] and df["frame"].isna().all() and (df["sample"] == 0).all()
    assert df["start_frame"].dtype == np.int64


PRED_BAD = {
    "missing": ("agent_id,frame,x,y\n1,0,2,3\n", "{p}:1: no start_frame, step column in the header (agent_id, frame, x, y); "
                "expected columns agent_id, start_frame, step, x, y (names accepted, case-insensitive, start_frame: "
                "start_frame/startframe/first_frame; step: step)"),
    "step": ("agent_id,start_frame,step,x,y\n1,0,1.5,2,3\n", "{p}:2: step '1.5' is not a whole number >= 1"),
    "step0": ("agent_id,start_frame,step,x,y\n1,0,0,2,3\n", "{p}:2: step '0' is not a whole number >= 1"),
    "sample": ("agent_id,start_frame,sample,step,x,y\n1,0,-1,1,2,3\n", "{p}:2: sample '-1' is not a whole number >= 0"),
    "nan": ("agent_id,start_frame,step,x,y\n1,0,1,nan,3\n", "{p}:2: NaN value 'nan' in column x"),
    "duplicate": ("agent_id,start_frame,step,x,y\n1,0,1,2,3\n1,0,1,2,4\n",
                  "{p}:3: duplicate prediction for agent 1 start_frame 0 sample 0 step 1"),
}


@pytest.mark.parametrize("case", sorted(PRED_BAD))
def test_read_predictions_errors(tmp_path, case):
    text, expected = PRED_BAD[case]
    p = _write(tmp_path, "p.csv", text)
    assert _err(read_predictions, p) == expected.format(p=p)


def test_read_predictions_ndjson_errors(tmp_path):
    p = _write(tmp_path, "p.ndjson", _nd(SC, _track(prediction_number=0, scene_id=0), TR))
    assert _err(read_predictions, p) == (f"{p}:3: track row without prediction_number in a predictions file "
                                         "(TrajNet++ prediction rows carry prediction_number and scene_id)")
    p = _write(tmp_path, "p.ndjson", _nd(SC))
    assert _err(read_predictions, p) == f"{p}: no prediction rows (expected TrajNet++ track rows with prediction_number)"
    p = _write(tmp_path, "p.ndjson", _nd(_track(prediction_number=0, scene_id=0), _track(prediction_number=0, scene_id=0)))
    assert _err(read_predictions, p) == f"{p}:2: duplicate prediction for scene 0 prediction_number 0 agent 1 frame 10"
    p = _write(tmp_path, "p.ndjson", _nd(_track(prediction_number=-1, scene_id=0)))
    assert _err(read_predictions, p) == f"{p}:1: prediction_number -1 is negative"
    # older files: pred_number, no scene_id, no scene rows
    p = _write(tmp_path, "p.ndjson", _nd(_track(pred_number=1), _track(f=20, pred_number=1)))
    df = read_predictions(p)
    assert list(df["sample"]) == [1, 1] and list(df["scene_id"]) == [-1, -1] and list(df["step"]) == [1, 2]
    assert df["start_frame"].isna().all()


def test_writer_argument_errors(tmp_path):
    with pytest.raises(ValueError, match=r"pred must be \[B, p, 2\] or \[B, k, p, 2\], got shape \(2, 3\)"):
        write_predictions_csv(tmp_path / "x.csv", np.zeros((2, 3)), [1, 2], [0, 0], [0, 0], 10)
    with pytest.raises(ValueError, match=r"agent_id must have shape \[2\], got \(3,\)"):
        write_predictions_csv(tmp_path / "x.csv", np.zeros((2, 3, 2)), [1, 2, 3], [0, 0], [0, 0], 10)
    bad = np.zeros((1, 2, 2))
    bad[0, 1, 0] = np.nan
    assert _err(write_predictions_ndjson, tmp_path / "x.ndjson", bad, [1], [0], [0], 10) == (
        "a prediction is not finite (NaN or infinity); nothing written")
    assert not (tmp_path / "x.ndjson").exists()


# ------------------------------------------------------------------------ self-matching


def test_overlap_by_content_not_name(tmp_path):
    s3 = read_trajectories(DATA / "all" / "students003.txt")
    rng = np.random.default_rng(0)
    ids = s3["agent_id"].unique()
    relabel = dict(zip(ids, rng.permutation(len(ids)) + 5000.0))
    part = s3[(s3["frame"] >= 2000) & (s3["frame"] < 3000)]
    copy = part.assign(frame=part["frame"] * 3 + 77777, agent_id=part["agent_id"].map(relabel))
    assert bundled_overlap(copy) == ["students003"]
    counts = overlap_counts(copy)
    assert counts["stem"].tolist() == ["students003"] and counts["fraction"].iloc[0] > 0.9
    # read from a file with an innocent name, too
    p = _write_text(tmp_path / "my_mall.txt", copy.sort_values(["frame", "agent_id"]))
    assert bundled_overlap(read_tracks(p).table) == ["students003"]


@pytest.mark.parametrize("path", PARTS, ids=lambda p: p.stem)
def test_overlap_of_train_and_val_parts(path):
    assert bundled_overlap(read_trajectories(path)) == [_stem(path)]


def _stem(path):
    return path.stem.rsplit("_", 1)[0]


def test_overlap_of_a_mixture_and_at_other_rates(zara01):
    rng = np.random.default_rng(1)
    own = _random_walks(rng, 300)
    hotel = read_trajectories(DATA / "all" / "biwi_hotel.txt")
    few = hotel[hotel["agent_id"].isin(hotel["agent_id"].unique()[:3])]
    mix = pd.concat([own, few.assign(agent_id=few["agent_id"] + 10_000)], ignore_index=True)
    assert bundled_overlap(own) == [] and bundled_overlap(mix) == ["biwi_hotel"]
    # a 10 Hz copy (a quarter of its positions are the originals) and its 0.4 s resampling
    fast = _upsample_10hz(zara01)
    assert bundled_overlap(fast) == ["crowds_zara01"]
    tr = Tracks(table=fast, fps=10.0, frame_step=1, fmt="text", path="z10")
    assert bundled_overlap(to_model_rate(tr)[0]) == ["crowds_zara01"]
    # a 1.25 Hz copy and its 0.4 s resampling (half the positions interpolated)
    slow = zara01[zara01["frame"] % 20 == 0].reset_index(drop=True)
    tr = Tracks(table=slow, fps=1.25, frame_step=20, fmt="text", path="z125")
    assert bundled_overlap(slow) == ["crowds_zara01"] == bundled_overlap(to_model_rate(tr)[0])


def _random_walks(rng, n, steps=30, box=(0.0, 15.0, 0.0, 14.0)):
    """Pedestrian-like tracks in the UCY coordinate box, positions rounded to 1 cm."""
    start = rng.uniform([box[0], box[2]], [box[1], box[3]], size=(n, 2))
    head = rng.uniform(0, 2 * np.pi, n)
    turn = np.cumsum(rng.normal(0, 0.1, (n, steps)), axis=1) + head[:, None]
    vel = 0.5 * np.stack([np.cos(turn), np.sin(turn)], axis=-1)  # 1.25 m/s at 0.4 s
    pos = np.round(start[:, None] + np.cumsum(vel, axis=1), 2)
    t0 = rng.integers(0, 500, n) * 10
    frame = t0[:, None] + 10 * np.arange(steps)
    return pd.DataFrame({"frame": frame.ravel(), "agent_id": np.repeat(np.arange(n, dtype=float), steps),
                         "x": pos[..., 0].ravel(), "y": pos[..., 1].ravel()})


def test_no_overlap_on_unrelated_tracks():
    rng = np.random.default_rng(2)
    walks = _random_walks(rng, 3000)
    assert bundled_overlap(walks) == [] and overlap_counts(walks).empty


@needs_gc
def test_no_overlap_on_grand_central(gc):
    assert bundled_overlap(gc.table) == []
