"""``pfmap predict``: predictions for a user's own track file, streamed. Host-side.

The file is read in any format, put on the 0.4 s grid (``data.rates.to_model_rate``), windowed,
predicted and written chunk by chunk, so memory is the table, its index and one chunk. A
method that reads only the own track (``Predictor.context`` False) gets bare windows, faster.

* TrajNet++ scenes (``data.scenes``): each scene's primary (with ``neighbours``, its others)
  predicted over its last ``horizon`` frames from its observed frames alone, written keyed by
  ``scene_id`` in the input's order; ``all_windows`` predicts every window instead.
* Samples: prediction 0 is the method's own, 1..K-1 its sampler's draws (``seed``).
* Self-matching guard: every bundled sequence whose tracks the input holds (``data.overlap``)
  leaves the database of the data-driven methods, with a note.
* Obstacles: ``obstacles`` (OpenTraj ``map.xml``); with none given, a file in the coordinates
  of a bundled sequence with a map (``data.overlap.bundled_frame``) gets that map, as in
  ``evaluate``, with a note; ``obstacles="none"`` reads none.
* Scene memory (``pfmap_plus``): history files read and guarded by ``harness.memory.user_memory``;
  weights from ``--set memory_*`` or the memory's own ``harness.memory.self_check``."""
from __future__ import annotations

import dataclasses
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from pfmap_jax.data.formats import read_tracks
from pfmap_jax.data.overlap import bundled_frame, overlap_counts
from pfmap_jax.data.rates import MODEL_DT, check_fps, to_model_rate
from pfmap_jax.data.readers import bundled_map, read_obstacles
from pfmap_jax.data.scenes import plan_scenes, scene_windows, with_horizon
from pfmap_jax.data.windows import WindowConfig, iter_windows
from pfmap_jax.data.writers import PredictionWriter
from pfmap_jax.errors import DataError
from pfmap_jax.harness.memory import self_check, user_memory
from pfmap_jax.methods import Context, check_name, make as make_method, uses_database
from pfmap_jax.methods.base import check_count

PREDICT_CHUNK = 8192  # windows per predicted and written chunk


@dataclasses.dataclass
class PredictReport:
    """What ``predict_file`` did: counts, the notes it printed, and where the time went."""

    windows: int
    rows: int
    notes: list
    excluded: tuple  # bundled sequences left out of the database
    seconds: dict  # wall s: read (+ resample, guard), build (the method: database, matcher), windows,
    # predict, write (the writer thread's busy time, overlapped with the rest), total; the method's
    # own share is build + predict, host work the rest of total
    diagnostics: dict | None = None  # the method's Diagnostics summed over the chunks


def _sum_diagnostics(acc: dict | None, diag, n: int) -> dict:
    d = diag.asdict()
    if acc is None:
        return d
    out = {}
    for key, v in d.items():
        if key == "mean_scored":  # a mean over queries: weighted by chunk size
            out[key] = (acc[key] * acc["n"] + v * n) / max(acc["n"] + n, 1)
        elif key == "max_iterations":
            out[key] = max(acc[key], v)
        else:
            out[key] = acc[key] + v
    return out


# the diagnostics' counts in words (``models.common.Diagnostics``, both models' fields);
# a field not named here is shown as ``name = value``
_COUNTS = {  # field -> (its count in words, what none of them is called)
    "unreached": ("paths that did not reach their destination, a straight line instead", "unreached destinations"),
    "blocked_start": ("starts with no finite path, walked straight by the speed model", "blocked starts"),
    "goal_unreached": ("paths that end short of the goal, at the best reachable cell", "missed goals"),
    "scaled": ("grids scaled up so that the destination fits", "scaled grids"),
    "dest_outside_unscaled": ("destinations beyond the unscaled grid", "destinations beyond the unscaled grid"),
    "dest_outside_grid": ("destinations outside the grid, clipped into it", "destinations outside the grid"),
    "truncated": ("paths cut at their cell limit", "truncated paths"),
    "nonfinite_fallback": ("non-finite predictions replaced by constant velocity", "non-finite predictions"),
}


def diagnostics_line(method: str, diag: dict) -> str:
    """The summed diagnostics of a prediction run as one readable line: the counts that are not
    zero, in words with their share of the windows, the ones that are zero named together, the
    database structures scored per query and the most relaxation sweeps."""
    n = int(diag.get("n", 0))
    said, zero, other = [], [], []
    for key, v in diag.items():
        if key in _COUNTS:
            if v:
                said.append(f"{int(v)} {_COUNTS[key][0]} ({v / max(n, 1):.0%})")
            else:
                zero.append(_COUNTS[key][1])
        elif key == "mean_scored":
            other.append(f"{v:.0f} database structures scored per query")
        elif key == "max_iterations":
            other.append(f"at most {int(v)} relaxation sweeps")
        elif key != "n":
            other.append(f"{key} = {v}")
    parts = said + ([f"no {', '.join(zero)}"] if zero else []) + other
    return f"note: {method} on {n} windows: " + "; ".join(parts)


def guard_notes(path, table, method: str) -> tuple[tuple, list]:
    """(excluded stems, notes): the bundled sequences whose tracks ``table`` holds."""
    if not uses_database(method):
        return (), []
    counts = overlap_counts(table)
    if counts.empty:
        return (), []
    stems = tuple(sorted(counts["stem"]))
    what = ", ".join(f"{r.stem} ({r.agents} agents, {r.fraction:.0%} of the rows)" for r in counts.itertuples())
    return stems, [
        f"note: {path} holds tracks of bundled sequence(s) {what}; they leave the database of {method} "
        f"(built from every bundled training file but {', '.join(stems)}'s), so the model does not "
        f"match the file against its own answers"
    ]


def bundled_map_notes(path, table) -> tuple[tuple | None, list]:
    """(obstacles, notes): the obstacle map of the bundled sequence in whose coordinates
    ``table`` is, or (None, []) when it is in none that has a map."""
    stem = bundled_frame(table)
    where = bundled_map(stem) if stem is not None else None
    if where is None:
        return None, []
    return read_obstacles(where), [
        f"note: {path} is in the coordinates of bundled sequence {stem} (its positions are {stem}'s); its windows "
        f"get {stem}'s obstacle map {where.name}, as in `pfmap evaluate` (--obstacles none: no map)"]


def _out_format(out, out_format):
    name = Path(out).name.lower().removesuffix(".gz")
    return out_format or ("ndjson" if name.endswith((".ndjson", ".json")) else "csv")


def _plan(path, scenes, table, rate, horizon, obs_len):
    """``plan_scenes``, its errors saying how to predict without the scenes."""
    try:
        return plan_scenes(path, scenes, table, rate, horizon, obs_len)
    except DataError as err:
        if "--all-windows" in str(err):
            raise
        raise DataError(f"{err} (--all-windows predicts every window and ignores the scene rows)") from None


def _with_samples(forecast, k: int) -> np.ndarray:
    """[B, k, p, 2]: the prediction, then the first k - 1 draws (``Predictor.predict``'s rule)."""
    return forecast.samples if k >= 1 and forecast.samples is not None else forecast.world[:, None]


def predict_file(path, out, *, horizon=12, method="cvm", fmt=None, fps=None, frame_step=None, obstacles=None,
                 params=None, options=(), out_format=None, chunk: int = PREDICT_CHUNK, note=None, samples=0, seed=0,
                 neighbours: bool = False, all_windows: bool = False, memory=(), memory_fps=None) -> PredictReport:
    """Predict every f-frame window of ``path``, or its TrajNet++ scenes, and write ``out`` (CSV, or
    ndjson by name or ``out_format``). ``note(line)`` gets each note once every input is checked,
    later ones as they come. Output frames are the file's: step j at the last observed frame plus
    j ``RateInfo.model_step``."""
    t0 = time.perf_counter()
    say = note or (lambda line: None)
    notes = []

    def emit(lines):
        for line in lines:
            notes.append(line)
            say(line)

    check_name(method)
    if chunk < 1:
        raise DataError(f"chunk must be a positive number of windows, got {chunk}")
    k = 0 if samples in (0, None) else check_count(samples, "--samples")
    seed = check_count(seed, "--seed", least=0)
    if memory and method != "pfmap_plus":
        raise DataError(f"--memory: only pfmap_plus reads a scene memory, not {method}")
    bundled = obstacles is None  # the bundled map of a file in a bundled sequence's coordinates
    obs = None if bundled or str(obstacles) == "none" else read_obstacles(obstacles)  # before any note
    tracks = read_tracks(path, fmt=fmt, fps=fps, frame_step=frame_step)
    by_scene = bool(tracks.scenes) and not all_windows
    if neighbours and not by_scene:
        why = "--all-windows predicts every agent anyway" if tracks.scenes else f"{path} has no scene rows"
        raise DataError(f"--neighbours predicts the others of each TrajNet++ scene; {why}")
    if by_scene and _out_format(out, out_format) != "ndjson":
        raise DataError(f"{path} defines TrajNet++ scenes, whose predictions are ndjson rows keyed by scene_id: give "
                        f"--out a .ndjson name (or pass --all-windows to predict every window as CSV)")
    table, rate = to_model_rate(tracks)
    window = WindowConfig(pred_len=horizon)
    plan = _plan(path, tracks.scenes, table, rate, horizon, window.obs_len) if by_scene else None
    excluded, guard = guard_notes(path, table, method)
    layers = None
    if memory:
        if memory_fps is not None:
            memory_fps = check_fps(memory_fps, "--memory-fps")
        layers, found, (m_tables, m_steps) = user_memory(memory, table, rate.table_step, frame_step=frame_step,
                                                         fps=memory_fps if memory_fps is not None else fps)
        guard = guard + found
        if layers is not None and not any(key.startswith("memory_") for key, _ in options):
            pairs, line = self_check(m_tables, m_steps, window, options, params)
            options = tuple(options) + pairs
            guard = guard + [line]
    t_read = time.perf_counter() - t0

    t = time.perf_counter()

    def build(win):
        return make_method(method, Context(window=win, scene=None, params=params, options=tuple(options),
                                           exclude=excluded, memory=layers))

    predictor = build(window)
    if k and not predictor.can_sample:
        raise DataError(f"--samples: method {method} is deterministic ({predictor.sampler_note}); it draws no samples")
    t_build = time.perf_counter() - t
    if bundled and predictor.context:  # a method that reads only the own track sees no map
        obs, found = bundled_map_notes(path, table)
        guard = guard + found
    # every input checked: the notes, in the order of the steps that wrote them
    emit(tracks.notes + rate.notes + ([plan.note(path, window.obs_len)] if plan is not None else []) + guard)
    if plan is not None:
        return _predict_scenes(path, out, table, plan, window, method, predictor, build, k, seed, neighbours, obs,
                               chunk, emit, notes, excluded, t0, t_read, t_build)
    return _predict_windows(path, out, out_format, table, rate, window, method, predictor, k, seed, obs, chunk,
                            emit, notes, excluded, t0, t_read, t_build)


def _predict_windows(path, out, out_format, table, rate, window, method, predictor, k, seed, obs, chunk, emit,
                     notes, excluded, t0, t_read, t_build) -> PredictReport:
    """``predict_file`` for every window of the file, a chunk at a time: the text of chunk i is built
    and written on a second thread while chunk i + 1 is windowed and predicted (NumPy releases the
    GIL in the formatting); one chunk in flight, so memory stays two chunks."""
    frames = np.unique(table["frame"].to_numpy())
    t_windows = t_predict = 0.0
    t_write = [0.0]  # busy time of the writer thread
    n_short, short_ids, diag = 0, [], None

    def write(writer, args):
        t = time.perf_counter()
        writer.write(*args)
        t_write[0] += time.perf_counter() - t

    with PredictionWriter(out, fmt=out_format, k=max(k, 1), fps=1.0 / MODEL_DT) as writer, \
            ThreadPoolExecutor(1) as pool:
        pending = None
        t = time.perf_counter()
        for batch in iter_windows(table, window, chunk=chunk, name=Path(path).stem, obstacles=obs, future=False,
                                  context=predictor.context):
            t1 = time.perf_counter()
            t_windows += t1 - t
            forecast = predictor.predict(batch, samples=k, seed=seed) if k else predictor.predict(batch)
            t_predict += time.perf_counter() - t1
            t = time.perf_counter()
            if batch.size == 0:
                continue
            pred = _with_samples(forecast, k)
            if not np.isfinite(pred).all():
                raise DataError(f"{path}: method {method} produced a non-finite prediction")
            last = frames[np.searchsorted(frames, batch.start_frame) + batch.obs_steps - 1]
            args = (pred, batch.agent_id, rate.file_frame(batch.start_frame), rate.file_frame(last),
                    rate.model_step)
            if pending is not None:
                pending.result()  # raises what the writer raised
            pending = pool.submit(write, writer, args)
            short = batch.obs_steps < window.obs_len
            n_short += int(short.sum())
            short_ids += list(batch.agent_id[short][: max(0, 10 - len(short_ids))])
            if forecast.diagnostics is not None:
                diag = _sum_diagnostics(diag, forecast.diagnostics, batch.size)
            t = time.perf_counter()
        if pending is not None:
            pending.result()
    if n_short:
        ids = ", ".join(f"{a:g}" for a in short_ids)
        emit([f"note: {n_short} agent(s) seen in fewer than {window.obs_len} consecutive frames were "
              f"predicted from a front-padded track (one seen once stands still): {ids}"])
    if diag is not None:
        emit([diagnostics_line(method, diag)])
    total = time.perf_counter() - t0
    seconds = {"read": t_read, "build": t_build, "windows": t_windows, "predict": t_predict, "write": t_write[0],
               "total": total}
    return PredictReport(writer.windows, writer.rows, notes, excluded, seconds, diag)


def _predict_scenes(path, out, table, plan, window, method_name, predictor, build, k, seed, neighbours, obs, chunk,
                    emit, notes, excluded, t0, t_read, t_build) -> PredictReport:
    """``predict_file`` for a file with TrajNet++ scenes, a chunk of scenes at a time. An other last
    seen ``g`` steps early is predicted at horizon ``p + g_max`` (a second predictor) and its steps
    ``g + 1 .. g + p`` written."""
    p = window.pred_len
    per = chunk if not neighbours else max(1, chunk // 16)
    longer, t_windows, t_predict, n_short, n_gap, diag = {}, 0.0, 0.0, 0, 0, None
    with PredictionWriter(out, fmt="ndjson", k=max(k, 1), fps=1.0 / MODEL_DT) as writer:
        for lo in range(0, plan.size, per):
            t = time.perf_counter()
            sb = scene_windows(table, plan, window, lo, min(plan.size, lo + per), neighbours=neighbours,
                               name=Path(path).stem, obstacles=obs, context=predictor.context)
            t1 = time.perf_counter()
            t_windows += t1 - t
            fc = predictor.predict(sb.batch, samples=k, seed=seed) if k else predictor.predict(sb.batch)
            pred = _with_samples(fc, k)  # [B, k, p, 2]
            if fc.diagnostics is not None:
                diag = _sum_diagnostics(diag, fc.diagnostics, sb.batch.size)
            late = np.flatnonzero(sb.gap > 0)
            if late.size:
                P = p + int(plan.n_obs.max()) - 1
                if P not in longer:
                    longer[P] = build(WindowConfig(pred_len=P))
                wide = with_horizon(sb.batch.take(late), P)
                fc = longer[P].predict(wide, samples=k, seed=seed) if k else longer[P].predict(wide)
                ext = _with_samples(fc, k)  # [L, k, P, 2]
                steps = sb.gap[late][:, None] + np.arange(p)  # [L, p]
                pred[late] = np.take_along_axis(ext, steps[:, None, :, None], axis=2)
                n_gap += late.size
            t_predict += time.perf_counter() - t1
            if not np.isfinite(pred).all():
                raise DataError(f"{path}: a scene prediction is not finite")
            writer.write_scenes(plan.rows, pred, sb.batch.agent_id, sb.scene, plan.last_obs[sb.scene], plan.step)
            n_short += int((sb.batch.obs_steps < window.obs_len).sum())
    if n_short:
        emit([f"note: {n_short} agent(s) seen in fewer than {window.obs_len} of a scene's observed frames were "
              f"predicted from a front-padded track"])
    if n_gap:
        emit([f"note: {n_gap} neighbour(s) left their scene before its last observed frame; each was predicted from "
              f"its last window at a longer horizon, and the steps on the scene's predicted frames written"])
    if diag is not None:
        emit([diagnostics_line(method_name, diag)])
    total = time.perf_counter() - t0
    seconds = {"read": t_read, "build": t_build, "windows": t_windows, "predict": t_predict, "write": 0.0,
               "total": total}
    return PredictReport(writer.windows, writer.rows, notes, excluded, seconds, diag)
