"""Scene memory for the harness: the layers (``maps.memory``) of a user's history files
(``pfmap predict --memory``) or of a bundled scene's same-site training files (``pfmap
evaluate --memory auto``), with their guards. Host-side; every failure is a one-line
``DataError``.

* A memory file is read like the input (``data.formats.read_tracks``: any supported format,
  the ndjson scene rows' fps, else ``fps``, else 2.5) and put on the model's 0.4 s grid
  (``data.rates.to_model_rate``).
* A file that holds the input's own tracks (at least half of the input's positions, on the
  1 cm grid of the database guard ``data.overlap``) leaves the memory, with a note: the model
  must not learn the site from the answers it is scored on.
* Another frame rate: a text file carries no time, so a memory recorded at another rate
  than the one assumed looks like people walking faster or slower. When the median walking
  step of the memory and of the input differ by more than ``RATE_RATIO`` x, it is an error
  that names ``--memory-fps``.
* A memory whose density covers none of the input's positions (another site, other
  coordinates) is an error.

Weights on a user's site (``self_check``): no validation split exists there, so the memory
checks itself. Each memory table is cut in time: the memory of its first ``1 - HOLD`` of
frames predicts the windows of its last ``HOLD`` (the future of the site, as the input is),
with each candidate row of weights: all 0 and every non-zero row chosen on the bundled
validation (``methods.plus.MEMORY_LOSO``). The row with the least ADE + FDE there wins; a
non-zero row must gain ``SELF_MARGIN`` metres over all 0, on at least ``SELF_MIN`` held-out
windows (at most ``SELF_MAX``, by even stride), or the weights stay 0 (``MEMORY_POOLED``, the pooled validation's choice). The full
memory is then used with the winning row. ``--set memory_*`` skips the check.
"""
from __future__ import annotations

import sys

import numpy as np

from pfmap_jax import methods
from pfmap_jax.data.formats import read_tracks
from pfmap_jax.data.overlap import _position_keys
from pfmap_jax.data.rates import to_model_rate
from pfmap_jax.data.readers import file_stem, read_trajectories, split_files
from pfmap_jax.data.sites import memory_files
from pfmap_jax.data.windows import concat, windows_from_frame
from pfmap_jax.errors import DataError
from pfmap_jax.harness.agent_scores import world_future
from pfmap_jax.harness.noise import file_seed, noisy_frame
from pfmap_jax.maps.memory import MemoryLayers, build_layers, check_covers
from pfmap_jax.methods.plus import MEMORY_KEYS, MEMORY_LOSO

HOLD, SELF_MARGIN, SELF_MIN, SELF_MAX = 0.2, 0.002, 50, 2000
RATE_RATIO = 2.0  # median walking steps further apart than this: another frame rate
OWN_TRACKS = 0.5  # share of the input's positions a memory file must hold to be the input's own tracks
MEMORY_CHOICES = ("auto", "none")
BUNDLED_STEP = 10  # ETH/UCY frame numbers per 0.4 s step


def _walking_steps(table, step: int) -> np.ndarray:
    """Distances walked per 0.4 s step by the moving points of a model-rate table."""
    d = table.sort_values(["agent_id", "frame"], kind="stable")
    f, a = d["frame"].to_numpy(), d["agent_id"].to_numpy()
    xy = d[["x", "y"]].to_numpy(np.float64)
    nxt = (a[1:] == a[:-1]) & (f[1:] - f[:-1] == step)
    v = np.linalg.norm(xy[1:][nxt] - xy[:-1][nxt], axis=1)
    return v[v > 0.05]


def _median(v) -> float:
    return float(np.median(v)) if len(v) else float("nan")


def _own_share(table, input_table) -> float:
    """Share of the input's positions (1 cm grid) that ``table`` holds."""
    k_in, ok_in = _position_keys(input_table["x"].to_numpy(), input_table["y"].to_numpy())
    k_m, ok_m = _position_keys(table["x"].to_numpy(), table["y"].to_numpy())
    if not ok_in.any():
        return 0.0
    return float(np.isin(k_in[ok_in], k_m[ok_m]).mean())


def user_memory(paths, input_table, input_step: int, *, fps=None, frame_step=None, fmt=None):
    """(MemoryLayers or None, notes, (tables, steps)) of a user's memory files for the
    model-rate ``input_table`` (frame numbers ``input_step`` apart). None when every file held
    the input's own tracks."""
    tables, steps, notes = [], [], []
    for path in paths:
        tracks = read_tracks(path, fmt=fmt, fps=fps, frame_step=frame_step)
        table, rate = to_model_rate(tracks)
        share = _own_share(table, input_table)
        if share >= OWN_TRACKS:
            notes.append(f"note: memory file {path} holds {share:.0%} of the input's positions (the input's own "
                         f"tracks); it leaves the memory, so the model does not learn the site from its answers")
            continue
        tables.append(table)
        steps.append(rate.table_step)
        notes.append(f"note: memory file {path}: {len(table)} points, {table['agent_id'].nunique()} agents "
                     f"(at 0.4 s steps)")
    if not tables:
        return None, notes + ["note: no memory left: the model runs without scene memory"], ((), ())
    v_in = _median(_walking_steps(input_table, input_step))
    v_m = _median(np.concatenate([_walking_steps(t, s) for t, s in zip(tables, steps)]))
    if np.isfinite(v_in) and np.isfinite(v_m) and max(v_in / v_m, v_m / v_in) > RATE_RATIO:
        raise DataError(f"memory: people walk {v_m:.2f} m per 0.4 s step in it against {v_in:.2f} m in the input: "
                        f"recorded at another frame rate? give the memory's rate with --memory-fps")
    mem = build_layers(tables, steps)
    share = check_covers(mem, input_table[["x", "y"]].to_numpy(np.float64))
    notes.append(f"note: scene memory of {sum(len(t) for t in tables)} points covers {share:.0%} of the input's "
                 f"positions")
    return mem, notes, (tables, steps)


def noisy_memory(paths, sigma: float = 0.0, seed: int = 0) -> list:
    """The track tables of bundled memory files with ``sigma`` metres of tracker noise (each file
    its own seed, ``memory:STEM``: a tracker's history is as noisy as its output)."""
    return [noisy_frame(read_trajectories(p), sigma, file_seed("memory:" + file_stem(p), sigma, seed)) for p in paths]


def scene_memory(scene: str, memory: str = "auto", note=None, sigma: float = 0.0, seed: int = 0):
    """The memory of a bundled scene's test windows under ``--memory`` (``auto``: the training
    files of the test files' site, ``data.sites.memory_files``; ``none``: None), with ``sigma``
    of tracker noise on its files (``noisy_memory``). ``note(line)`` (default: stderr) gets the
    files and their point counts."""
    if memory not in MEMORY_CHOICES:
        raise DataError(f"--memory {memory}: expected {' | '.join(MEMORY_CHOICES)}")
    if memory == "none":
        return None
    say = note or (lambda line: print(line, file=sys.stderr))
    tests = {file_stem(p) for p in split_files(scene, "test")}
    files = sorted({p for fs in memory_files(scene, "test").values() for p in fs})
    own = [p for p in files if file_stem(p) in tests]
    if own:  # the site table never lists them; kept as the guard of a changed table
        say(f"note: {scene}: memory files {', '.join(p.name for p in own)} hold test tracks; they leave the memory")
        files = [p for p in files if p not in own]
    if not files:
        say(f"note: {scene}: no memory (its site has no other training recording): the model without memory")
        return None
    tables = noisy_memory(files, sigma, seed)
    say(f"note: {scene}: scene memory from " + ", ".join(f"{p.name} ({len(t)} points)" for p, t in zip(files, tables)))
    return build_layers(tables, BUNDLED_STEP)


def split_in_time(table, hold: float = HOLD):
    """(first part, last ``hold`` of the frames) of a track table."""
    f = table["frame"].to_numpy()
    cut = np.quantile(f, 1.0 - hold)
    return table[f < cut], table[f >= cut]


def candidate_rows() -> list[dict]:
    """All-zero and every distinct non-zero row of ``MEMORY_LOSO`` (chosen on bundled validation)."""
    rows = [{k: 0.0 for k in MEMORY_KEYS}]
    for r in MEMORY_LOSO.values():
        r = {k: float(r[k]) for k in MEMORY_KEYS}
        if any(r.values()) and r not in rows:
            rows.append(r)
    return rows


def self_check(tables, steps, window, options=(), params=None):
    """(option pairs of the winning row, note line): the module docstring's self-check of a
    user's memory tables (model-rate, frame numbers ``steps`` apart) at ``window``."""
    firsts, lasts = zip(*(split_in_time(t) for t in tables))
    keep = [i for i, f in enumerate(firsts) if len(f)]
    zero = candidate_rows()[0]
    if not keep:
        return tuple(zero.items()), "note: memory self-check: too short to hold out a part; memory weights 0"
    mem = build_layers([firsts[i] for i in keep], [steps[i] for i in keep])
    batch = concat([windows_from_frame(lasts[i], window, name="memory") for i in keep])
    if batch.size < SELF_MIN:
        return tuple(zero.items()), (f"note: memory self-check: {batch.size} held-out windows (< {SELF_MIN}); "
                                     f"memory weights 0, the model without memory")
    if batch.size > SELF_MAX:  # an even-stride subsample bounds the check's time
        batch = batch.take(np.arange(0, batch.size, -(-batch.size // SELF_MAX)))
    truth = world_future(batch)
    scores = []
    for row in candidate_rows():
        ctx = methods.Context(window=window, params=params, memory=mem, options=tuple(options) + tuple(row.items()))
        e = np.linalg.norm(np.asarray(methods.make("pfmap_plus", ctx)(batch)) - truth, axis=-1)
        scores.append((e.mean() + e[:, -1].mean(), e.mean(), e[:, -1].mean(), row))
    best = min(scores, key=lambda x: x[0])
    if scores[0][0] - best[0] < SELF_MARGIN:
        best = scores[0]
    what = ", ".join(f"{k}={v:g}" for k, v in best[3].items())
    return tuple(best[3].items()), (
        f"note: memory self-check on {batch.size} windows of the memory's last {HOLD:.0%} of frames (memory of the "
        f"rest): {what} (ADE/FDE {best[1]:.3f}/{best[2]:.3f} against {scores[0][1]:.3f}/{scores[0][2]:.3f} "
        f"without memory)")
