"""TrajNet++ scenes: which agents a scene asks for, from which frames, at which frames. Host-side.

A scene row ``{"scene": {"id", "p", "s", "e", "fps", "tag"}}`` names its primary ``p`` and its
frames ``s .. e``; the last ``horizon`` are predicted, from the observed frames before them
alone (the model reads the last f = 8). Its others are every agent with a row in its observed
frames; one last seen ``g`` steps early is predicted at horizon ``p + g`` (``gap``)."""
from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
import pandas as pd

from pfmap_jax.data.windows import WindowConfig, concat, empty_batch, windows_from_frame
from pfmap_jax.errors import DataError
from pfmap_jax.types import Batch


@dataclasses.dataclass(frozen=True)
class ScenePlan:
    """The scenes of a file, checked (``plan_scenes``); frames in the file's numbering.

    rows: the scene dicts (with ``line``); primary [S]; start [S]; last_obs [S]; n_obs [S]; step;
    horizon."""

    rows: list
    primary: np.ndarray
    start: np.ndarray
    last_obs: np.ndarray
    n_obs: np.ndarray
    step: int
    horizon: int

    @property
    def size(self) -> int:
        return len(self.rows)

    def note(self, path, obs_len: int) -> str:
        lo, hi = int(self.n_obs.min()), int(self.n_obs.max())
        seen = f"{lo}" if lo == hi else f"{lo} to {hi}"
        return (f"note: {path}: {self.size} TrajNet++ scene(s): each scene's primary pedestrian is predicted over the "
                f"scene's last {self.horizon} frames from its {seen} observed frames, the last {obs_len} of them "
                f"(TrajNet++ observes 9; the model reads 8, the earlier frames enter the history only); rows "
                f"outside a scene's observed frames are not read")


def _where(sc) -> str:
    return f"scene {sc['id']:g}"


def plan_scenes(path, scenes: list, table: pd.DataFrame, rate, horizon: int, obs_len: int) -> ScenePlan:
    """Check ``scenes`` (``Tracks.scenes``) against ``table`` (``to_model_rate``'s, with its
    ``RateInfo`` ``rate``) for prediction at ``horizon`` steps from ``obs_len`` frames."""
    if rate.resampled:
        raise DataError(
            f"{path}: scenes are predicted at the file's own frames, which needs one frame step to be 0.4 s "
            f"(TrajNet++'s 2.5 fps) on one grid of frames; this file was resampled to it ({rate.notes[0][6:]}). "
            f"Pass --all-windows to use every window of the resampled tracks instead")
    step = int(rate.model_step)
    s = np.array([sc["s"] for sc in scenes], np.float64)
    e = np.array([sc["e"] for sc in scenes], np.float64)
    primary = np.array([sc["p"] for sc in scenes], np.float64)
    for name, v in (("s", s), ("e", e)):
        bad = np.flatnonzero(v % 1 != 0)
        if bad.size:
            sc = scenes[bad[0]]
            raise DataError(f"{path}:{sc['line']}: {_where(sc)} has {name} = {sc[name]:g}, not a whole frame number")
    span = e - s
    bad = np.flatnonzero((span < 0) | (span % step != 0))
    if bad.size:
        sc = scenes[bad[0]]
        raise DataError(f"{path}:{sc['line']}: {_where(sc)} spans frames {sc['s']:g} to {sc['e']:g}, not a whole "
                        f"number of the file's frame steps ({step} frames = 0.4 s)")
    n_obs = (span // step + 1 - horizon).astype(np.int64)
    bad = np.flatnonzero(n_obs < obs_len)
    if bad.size:
        sc = scenes[bad[0]]
        raise DataError(
            f"{path}:{sc['line']}: {_where(sc)} has {int(span[bad[0]] // step) + 1} frames ({sc['s']:g} to "
            f"{sc['e']:g}); predicting its last {horizon} leaves {max(int(n_obs[bad[0]]), 0)} observed, fewer than "
            f"{obs_len} (TrajNet++ scenes have 21: 9 observed, 12 predicted)")
    last_obs = (e - horizon * step).astype(np.int64)
    # the primary at each of the last obs_len observed frames
    S = len(scenes)
    want = pd.DataFrame({"scene": np.repeat(np.arange(S), obs_len), "agent_id": np.repeat(primary, obs_len),
                         "frame": (last_obs[:, None] - step * np.arange(obs_len)[::-1]).reshape(-1)})
    have = table[["agent_id", "frame"]].drop_duplicates()
    hit = want.merge(have.assign(ok=True), on=["agent_id", "frame"], how="left")["ok"].notna().to_numpy()
    if not hit.all():
        i = int(want["scene"].to_numpy()[np.argmin(hit)])
        sc = scenes[i]
        missing = want["frame"].to_numpy()[(want["scene"].to_numpy() == i) & ~hit]
        if not (table["agent_id"].to_numpy() == primary[i]).any():
            raise DataError(f"{path}:{sc['line']}: {_where(sc)} names pedestrian {sc['p']:g}, who has no track in "
                            f"the file")
        shown = ", ".join(f"{f:g}" for f in missing[:5]) + (", ..." if len(missing) > 5 else "")
        raise DataError(
            f"{path}:{sc['line']}: {_where(sc)}: its primary pedestrian {sc['p']:g} is missing at observed frame(s) "
            f"{shown}; it must be seen at each of the scene's last {obs_len} observed frames "
            f"({last_obs[i] - step * (obs_len - 1):g} to {last_obs[i]:g})")
    return ScenePlan(list(scenes), primary, s.astype(np.int64), last_obs, n_obs, step, int(horizon))


class SceneBatch(NamedTuple):
    """The windows of a range of scenes (``scene_windows``)."""

    batch: Batch  # [B] windows, each scene's together, its primary first, then its others by id
    scene: np.ndarray  # [B] int64 index of the window's scene in ``ScenePlan.rows``
    gap: np.ndarray  # [B] int64 steps from the window's last frame to its scene's last observed frame


def scene_windows(table: pd.DataFrame, plan: ScenePlan, window: WindowConfig, lo: int, hi: int, *,
                  neighbours: bool = False, name: str = "", obstacles=None, context: bool = True) -> SceneBatch:
    """Windows of scenes ``lo .. hi - 1``: each primary, with ``neighbours`` its others, cut from the
    scene's observed frames alone (``windows_from_frame(future=False)``'s windows)."""
    frames = table["frame"].to_numpy()
    parts, scene, gap = [], [], []
    for i in range(lo, hi):
        a = np.searchsorted(frames, plan.start[i], "left")
        b = np.searchsorted(frames, plan.last_obs[i], "right")
        batch = windows_from_frame(table.iloc[a:b], window, name=name, obstacles=obstacles, future=False,
                                   context=context)
        u = frames[a:b][np.r_[True, np.diff(frames[a:b]) != 0]]  # the scene's frames present
        last = u[np.searchsorted(u, batch.start_frame) + batch.obs_steps - 1]
        is_p = batch.agent_id == plan.primary[i]
        first = np.flatnonzero(is_p & (last == plan.last_obs[i]))[:1]
        take = first
        if neighbours:
            o = np.flatnonzero(~is_p)
            o = o[np.lexsort((-last[o], batch.agent_id[o]))]  # by agent, its latest window first
            o = o[np.r_[True, batch.agent_id[o][1:] != batch.agent_id[o][:-1]]] if o.size else o
            take = np.concatenate([first, o])
        parts.append(batch.take(take))
        scene.append(np.full(len(take), i, np.int64))
        gap.append(((plan.last_obs[i] - last[take]) // plan.step).astype(np.int64))
    if not parts:
        return SceneBatch(empty_batch(window), np.zeros(0, np.int64), np.zeros(0, np.int64))
    return SceneBatch(concat(parts), np.concatenate(scene), np.concatenate(gap))


def with_horizon(batch: Batch, pred_len: int) -> Batch:
    """A prediction-mode batch (no future known) with room for ``pred_len`` steps: ``fut`` and
    ``nbr_fut`` zeros of that length, their masks False (what ``windows_from_frame(future=False)``
    builds for a window of that horizon)."""
    B, K = batch.nbr.shape[:2]
    return batch._replace(fut=np.zeros((B, pred_len, 2)), nbr_fut=np.zeros((B, K, pred_len, 2)),
                          nbr_fut_mask=np.zeros((B, K, pred_len), bool))


def scene_truth(path, table: pd.DataFrame, plan: ScenePlan):
    """The truth of every scene for scoring, TrajNet++'s way.

    Returns: truth [S, p, 2] the primary at the predicted frames; frames [S, p]; others
    [S, M, p, 2] and others_mask [S, M, p]: the agents of the observed frames. A primary missing
    at a predicted frame is a ``DataError``."""
    S, p, d = plan.size, plan.horizon, plan.step
    fr = plan.last_obs[:, None] + d * np.arange(1, p + 1)  # [S, p]
    pos = table.set_index(["agent_id", "frame"])[["x", "y"]]
    pos = pos[~pos.index.duplicated()]
    key = pd.MultiIndex.from_arrays([np.repeat(plan.primary, p), fr.reshape(-1)])
    got = pos.reindex(key).to_numpy()
    miss = np.isnan(got[:, 0]).reshape(S, p)
    if miss.any():
        i = int(np.argmax(miss.any(axis=1)))
        sc = plan.rows[i]
        shown = ", ".join(f"{f:g}" for f in fr[i][miss[i]][:5])
        raise DataError(f"{path}:{sc['line']}: {_where(sc)}: the truth has no row of its primary pedestrian "
                        f"{sc['p']:g} at predicted frame(s) {shown} (a TrajNet++ test file holds only the observed "
                        f"frames; score against its test_private file)")
    truth = got.reshape(S, p, 2)
    frames = table["frame"].to_numpy()
    agents = table["agent_id"].to_numpy()
    nb = []
    for i in range(S):
        a = np.searchsorted(frames, plan.start[i], "left")
        b = np.searchsorted(frames, plan.last_obs[i], "right")
        ids = np.unique(agents[a:b])
        nb.append(ids[ids != plan.primary[i]])
    M = max([len(n) for n in nb] + [1])
    cnt = np.array([len(n) for n in nb])
    si = np.repeat(np.arange(S), cnt)
    rank = np.arange(len(si)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    ids = np.concatenate(nb) if nb else np.zeros(0)
    key = pd.MultiIndex.from_arrays([np.repeat(ids, p), fr[si].reshape(-1)])
    xy = pos.reindex(key).to_numpy().reshape(len(si), p, 2)
    others = np.zeros((S, M, p, 2))
    mask = np.zeros((S, M, p), bool)
    ok = ~np.isnan(xy[..., 0])
    others[si, rank] = np.where(ok[..., None], xy, 0.0)
    mask[si, rank] = ok
    return truth, fr, others, mask
