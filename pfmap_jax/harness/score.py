"""``pfmap score``: any model's predictions scored against a track file, under our protocol.

Host-side. The truth is read as ``pfmap predict`` reads its input and cut into the windows of
the protocol (``sgan`` by default, as ``pfmap evaluate``); a prediction is scored when its
(agent_id, start_frame) is one of them, others are counted (``no_truth``), as are truth windows
without one. Metrics: ADE, FDE and success rates of each window's first sample (TrajNet++'s
prediction 0), ``min_ade_k`` / ``min_fde_k`` (``distribution.min_of_k``) and ``col_gt``
(``agent_scores``' Col-II, as ``evaluate``).

TrajNet++ scenes (scene rows in the truth, scene-keyed ndjson predictions): each scene's
primary is scored as TrajNet++'s evaluator does, prediction 0 at the scene's last p frames,
``col_gt`` against every agent of its observed frames; ``all_windows`` joins by windows.

Predictions must line up with the truth (the same k and steps 1..p everywhere, frames on the
truth's grid), else a one-line ``DataError``; a truth window whose frames are unevenly spaced
is left out with a note."""
from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np
import pandas as pd

from pfmap_jax.data.formats import read_tracks
from pfmap_jax.data.others import track_index, window_others
from pfmap_jax.data.predictions import read_predictions
from pfmap_jax.data.rates import to_model_rate
from pfmap_jax.data.readers import file_stem
from pfmap_jax.data.scenes import plan_scenes, scene_truth
from pfmap_jax.data.windows import WindowConfig, fingerprint, windows_from_frame
from pfmap_jax.errors import DataError
from pfmap_jax.harness.agent_scores import world_future
from pfmap_jax.harness.agent_scores import gt_collisions
from pfmap_jax.harness.collisions import collisions
from pfmap_jax.harness.distribution import min_of_k
from pfmap_jax.harness.metrics import summarize

METRICS = ["n", "ade", "fde", "success_1_2s", "success_final", "min_ade_k", "min_fde_k", "col_gt"]
SCENES = "trajnet++ scenes"  # Score.protocol of scene scoring
_WINDOW_BLOCK = 512  # windows per block of the others' futures [W, M, p, 2]


@dataclasses.dataclass
class Score:
    """A finished scoring: the metrics and what they were computed on."""

    metrics: dict  # METRICS -> value
    protocol: str
    horizon: int
    k: int  # samples per window
    fingerprint: str  # of the scored windows (data.windows.fingerprint)
    truth_windows: int  # samples of the truth file under the protocol
    scored: int
    no_truth: int  # predicted windows that are no sample of the truth
    unpredicted: int  # truth windows without a prediction
    uneven: int  # truth windows left out: frames not evenly spaced
    notes: list

    def header(self) -> str:
        what = "scenes" if self.protocol == SCENES else "windows"
        return (f"protocol: {self.protocol}, p={self.horizon}, k={self.k}: {self.scored} of {self.truth_windows} truth "
                f"{what} scored, {what} {self.fingerprint}; {self.no_truth} predicted {what} have no ground "
                f"truth, {self.unpredicted} truth {what} no prediction")

    def row(self) -> dict:
        return {"protocol": self.protocol, "horizon": self.horizon, "k": self.k, "fingerprint": self.fingerprint,
                "truth_windows": self.truth_windows, "no_truth": self.no_truth, "unpredicted": self.unpredicted,
                **self.metrics}


def _pred_windows(path, preds: pd.DataFrame, horizon):
    """Validated predictions -> (keys DataFrame agent_id, start_frame [W], xy [W, k, p, 2], frames [W, k, p])."""
    if preds["start_frame"].isna().any():
        raise DataError(f"{path}: predictions without a start frame (an ndjson scene without a scene row, or a "
                        f"start_frame column with gaps) cannot be matched to windows")
    g = preds.groupby(["agent_id", "start_frame", "sample"], sort=False)["step"]
    size, top = g.size().to_numpy(), g.max().to_numpy()
    p = int(size.max())
    bad = np.flatnonzero((size != p) | (top != size))
    if bad.size:
        key = g.size().index[bad[0]]
        raise DataError(f"{path}: agent {key[0]:g} start_frame {key[1]:g} sample {key[2]} has steps missing "
                        f"(every window needs steps 1..p once; p is {p} elsewhere in the file)")
    if horizon is not None and p != horizon:
        raise DataError(f"{path}: predictions have {p} steps per window but --horizon is {horizon}")
    per = preds.groupby(["agent_id", "start_frame"], sort=False)["sample"].nunique()
    k = int(per.iloc[0])
    if (per != k).any():
        key = per.index[np.argmax(per.to_numpy() != k)]
        raise DataError(f"{path}: agent {key[0]:g} start_frame {key[1]:g} has {per.loc[key]} samples, another "
                        f"window {k}; every window needs the same number of samples")
    W = len(per)
    xy = preds[["x", "y"]].to_numpy(np.float64).reshape(W, k, p, 2)
    frames = preds["frame"].to_numpy(np.float64).reshape(W, k, p)
    keys = per.index.to_frame(index=False)
    return keys, xy, frames


def score_file(pred_path, truth_path, *, horizon=None, protocol: str = "sgan", fmt=None, pred_format=None,
               fps=None, frame_step=None, all_windows: bool = False) -> Score:
    """Score the predictions file ``pred_path`` against the track file ``truth_path`` (module docstring)."""
    notes = []
    preds = read_predictions(pred_path, fmt=pred_format)
    tracks = read_tracks(truth_path, fmt=fmt, fps=fps, frame_step=frame_step)
    table, rate = to_model_rate(tracks)
    notes += tracks.notes + rate.notes
    if tracks.scenes and not all_windows and "scene_id" in preds and (preds["scene_id"] >= 0).all():
        return _score_scenes(pred_path, truth_path, preds, tracks, table, rate, horizon, notes)
    keys, xy, pframes = _pred_windows(pred_path, preds, horizon)
    W, k, p, _ = xy.shape
    window = WindowConfig(pred_len=p, protocol=protocol)
    batch = windows_from_frame(table, window, name=file_stem(truth_path), context=False)
    frames = np.unique(table["frame"].to_numpy())
    f = window.obs_len
    s_idx = np.searchsorted(frames, batch.start_frame)
    fut_fr = frames[np.minimum(s_idx[:, None] + f + np.arange(p), len(frames) - 1)]  # [B, p] table numbering
    last_fr = frames[s_idx + f - 1]
    even = np.all(fut_fr == last_fr[:, None] + rate.table_step * np.arange(1, p + 1), axis=1)

    # predictions on the truth's grid (table numbering: file frame * frame_scale)
    have_frames = not np.isnan(pframes).any()
    if have_frames:
        tf = pframes * rate.frame_scale
        off = np.abs(tf - np.rint(tf)) > 1e-6
        off |= (np.rint(tf).astype(np.int64) - rate.origin * rate.frame_scale) % rate.table_step != 0
        if off.any():
            w_, s_, j_ = np.argwhere(off)[0]
            raise DataError(
                f"{pred_path}: agent {keys['agent_id'][w_]:g} start_frame {keys['start_frame'][w_]:g} step {j_ + 1} "
                f"is at frame {pframes[w_, s_, j_]:g}, not on the frame grid of {truth_path} (frame "
                f"{rate.origin:g} plus multiples of {rate.model_step:g})")
    else:
        notes.append(f"note: {pred_path} has no frame column; step j is taken as the truth's j-th future frame")

    # match (agent, start_frame) to the truth's samples
    tkey = pd.DataFrame({"agent_id": batch.agent_id.astype(np.float64),
                         "start_frame": rate.file_frame(batch.start_frame).astype(np.float64),
                         "t": np.arange(batch.size)})
    pkey = keys.astype(np.float64).assign(w=np.arange(W))
    m = pkey.merge(tkey, on=["agent_id", "start_frame"], how="inner").sort_values("t", kind="stable")
    wi, ti = m["w"].to_numpy(), m["t"].to_numpy()
    uneven = int((~even[ti]).sum())
    if uneven:
        notes.append(f"note: {uneven} truth window(s) span frames nobody was annotated in (their frames are not "
                     f"evenly spaced); left out: their step j is not j x 0.4 s after the last observation")
        wi, ti = wi[even[ti]], ti[even[ti]]
    if have_frames and len(wi):
        want = rate.file_frame(fut_fr[ti])  # [S, p]
        bad = pframes[wi] != want[:, None, :]
        if bad.any():
            r, s_, j_ = np.argwhere(bad)[0]
            raise DataError(
                f"{pred_path}: agent {keys['agent_id'][wi[r]]:g} start_frame {keys['start_frame'][wi[r]]:g} step "
                f"{j_ + 1} is at frame {pframes[wi[r], s_, j_]:g} but that window's step {j_ + 1} in {truth_path} is "
                f"frame {want[r, j_]:g}; predictions do not line up with the truth")
    unmatched = np.setdiff1d(np.arange(W), m["w"].to_numpy())
    why = _why_unmatched(keys.iloc[unmatched], table, rate, f, p, protocol) if len(unmatched) else ""
    if not len(m):
        raise DataError(f"{pred_path}: no predicted window is a {protocol} window of {truth_path} at p = {p}, "
                        f"nothing to score: {why}")
    if not len(wi):
        raise DataError(f"{pred_path}: every predicted window that is a window of {truth_path} spans frames nobody "
                        f"was annotated in ({uneven} windows: their frames are not evenly spaced), nothing to score")
    if why:
        notes.append(f"note: {len(unmatched)} predicted window(s) have no ground truth: {why}")
    scored = batch.take(ti)
    samples = xy[wi]  # [S, k, p, 2]
    truth = world_future(scored)
    met = summarize(samples[:, 0], truth)
    mn_ade, mn_fde = min_of_k(samples, truth)
    met["min_ade_k"], met["min_fde_k"] = float(np.mean(mn_ade)), float(np.mean(mn_fde))
    met["col_gt"] = _col_gt(table, s_idx[ti], batch.agent_id[ti], samples, f, p)
    return Score({c: met[c] for c in METRICS}, protocol, p, k, fingerprint(scored, window), batch.size, len(ti),
                 W - len(m), batch.size - len(m), uneven, notes)


def _score_scenes(pred_path, truth_path, preds, tracks, table, rate, horizon, notes) -> Score:
    """``score_file`` of scene-keyed predictions against a truth with TrajNet++ scenes (module docstring)."""
    size = preds.groupby(["scene_id", "agent_id", "sample"], sort=False).size()
    p = int(size.max())
    if (size != p).any():
        sid, a, m = size.index[int(np.argmax(size.to_numpy() != p))]
        raise DataError(f"{pred_path}: scene {sid} agent {a:g} prediction_number {m} has {size.loc[(sid, a, m)]} rows, "
                        f"others {p}; every prediction needs the same number of frames")
    if horizon is not None and p != horizon:
        raise DataError(f"{pred_path}: predictions have {p} frames per scene but --horizon is {horizon}")
    plan = plan_scenes(truth_path, tracks.scenes, table, rate, p, 1)
    truth, frames, others, mask = scene_truth(truth_path, table, plan)
    ids = np.array([sc["id"] for sc in plan.rows], np.float64)
    want = pd.DataFrame({"scene_id": ids, "agent_id": plan.primary, "si": np.arange(plan.size)})
    m = preds.assign(scene_id=preds["scene_id"].astype(np.float64)).merge(want, on=["scene_id", "agent_id"])
    m = m.sort_values(["si", "sample", "frame"], kind="stable")
    per = m.groupby("si", sort=True)["sample"].nunique()
    si = per.index.to_numpy()
    k = int(per.max()) if len(per) else 1
    if (per != k).any():
        i = int(si[np.argmax(per.to_numpy() != k)])
        raise DataError(f"{pred_path}: scene {ids[i]:g} has {per.loc[i]} predictions of its primary, another scene {k}; "
                        f"every scene needs the same number")
    got = m["frame"].to_numpy(np.float64).reshape(len(si), k, p)
    bad = got != frames[si][:, None, :]
    if bad.any():
        r, j, t = np.argwhere(bad)[0]
        raise DataError(f"{pred_path}: scene {ids[si[r]]:g} prediction_number {j} of primary pedestrian "
                        f"{plan.primary[si[r]]:g} is at frame {got[r, j, t]:g} where the truth's predicted frame "
                        f"{t + 1} is {frames[si[r], t]:g}; the frames must be the scene's last {p} (predictions of "
                        f"windows: pass --all-windows)")
    samples = m[["x", "y"]].to_numpy(np.float64).reshape(len(si), k, p, 2)
    met = summarize(samples[:, 0], truth[si])
    no_truth = int(len(np.setdiff1d(preds["scene_id"].unique().astype(np.float64), ids)))
    if not len(si):
        raise DataError(f"{pred_path}: no prediction is of a scene's primary pedestrian in {truth_path} (rows with "
                        f"the scene's scene_id and its p); predictions of windows: pass --all-windows")
    mn_ade, mn_fde = min_of_k(samples, truth[si])
    met["min_ade_k"], met["min_fde_k"] = float(np.mean(mn_ade)), float(np.mean(mn_fde))
    met["col_gt"] = float(np.asarray(collisions(samples, others[si], mask[si])).mean())
    rest = len(preds) - len(m)
    if rest:
        notes.append(f"note: {rest} prediction rows of other agents or scenes are not scored (TrajNet++ scores each "
                     f"scene's primary pedestrian)")
    h = hashlib.sha1(f"{SCENES}|{p}|".encode() + ";".join(f"{v:g}" for v in ids[si]).encode()).hexdigest()[:12]
    return Score({c: met[c] for c in METRICS}, SCENES, p, k, h, plan.size, len(si), no_truth,
                 plan.size - len(si), 0, notes)


def _why_unmatched(keys: pd.DataFrame, table: pd.DataFrame, rate, f: int, p: int, protocol: str) -> str:
    """Why the predicted windows ``keys`` (agent_id, start_frame) are no window of the truth, as one
    line: each reason counted, with an example (start frame not a truth frame; no such agent; not
    in the f frames; too few future frames; alone under sgan)."""
    frames = np.unique(table["frame"].to_numpy())
    agents, ai = np.unique(table["agent_id"].to_numpy(np.float64), return_inverse=True)
    F = len(frames)
    truth_key = np.sort(ai.reshape(-1).astype(np.int64) * F + np.searchsorted(frames, table["frame"].to_numpy()))
    a, sf = keys["agent_id"].to_numpy(np.float64), keys["start_frame"].to_numpy(np.float64)
    ts = sf * rate.frame_scale
    si = np.searchsorted(frames, np.rint(ts))
    on_grid = (np.abs(ts - np.rint(ts)) < 1e-6) & (si < F) & (frames[np.minimum(si, F - 1)] == np.rint(ts))
    aj = np.searchsorted(agents, a)
    known = (aj < len(agents)) & (agents[np.minimum(aj, len(agents) - 1)] == a)
    run = np.zeros(len(a), np.int64)  # frames present in a row from the start frame
    alive = on_grid & known
    for j in range(f + p):
        want = aj * F + si + j
        hit = alive & (si + j < F)
        r = np.minimum(np.searchsorted(truth_key, want), len(truth_key) - 1)
        alive = hit & (truth_key[r] == want)
        run += alive
    reason = np.select([~on_grid, ~known, run < f, run < f + p], ["grid", "agent", "absent", "horizon"], "protocol")
    step = f"{rate.model_step:g}"
    parts = []
    for r, text in (("grid", f"start at a frame that is none of the truth's (frame {rate.origin:g} plus multiples "
                              f"of {step}, where an agent is annotated)"),
                    ("agent", "are of agents the truth does not hold"),
                    ("absent", f"start where the truth does not hold their agent in the {f} observed frames"),
                    ("horizon", f"are of agents the truth holds for fewer than p = {p} future frames (at most "
                                f"{int(max(run[reason == 'horizon'].max(initial=f) - f, 0))}: another --horizon)"),
                    ("protocol", f"have their agent alone in its window (--protocol single counts them; "
                                 f"now {protocol})")):
        sel = np.flatnonzero(reason == r)
        if len(sel):
            parts.append(f"{len(sel)} {text}, e.g. agent {a[sel[0]]:g} start_frame {sf[sel[0]]:g}")
    return "; ".join(parts)


def _col_gt(table, s_idx, agent_id, samples, f, p) -> float:
    """Mean over windows and samples of TrajNet++ Col-II (module docstring): s_idx [S] the first
    observed frame index of each scored window in the table's frames, agent_id [S] its agent,
    samples [S, k, p, 2]. The others are built ``_WINDOW_BLOCK`` windows at a time."""
    ix = track_index(table)
    starts = np.unique(s_idx)
    hits = 0
    for lo in range(0, len(starts), _WINDOW_BLOCK):
        block = starts[lo:lo + _WINDOW_BLOCK]
        others = window_others(ix, block, f, p)
        rows = np.flatnonzero((s_idx >= block[0]) & (s_idx <= block[-1]))
        win = np.searchsorted(block, s_idx[rows])
        hits += int(gt_collisions(samples[rows], win, agent_id[rows], others).sum())
    return hits / (len(s_idx) * samples.shape[1])


def write(score: Score, out: Path) -> None:
    """``out/score.csv`` (one row) and ``out/score.json`` (the row, the counts and the notes)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    pd.DataFrame([score.row()]).to_csv(out / "score.csv", index=False, float_format="%.4f")
    (out / "score.json").write_text(json.dumps({**score.row(), "scored": score.scored, "uneven": score.uneven,
                                                "notes": score.notes}, indent=1, default=float) + "\n")
