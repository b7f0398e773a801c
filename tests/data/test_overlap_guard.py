"""The self-matching guard is as invariant as the matching: a bundled sequence is recognised
rotated, translated, mirrored, in cm or mm, with shifted frames, renumbered agents, a few
centimetres of noise, or only some of its agents or frames; a file of other bundled sequences
is not flagged; and predictions on a moved copy move with it."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from pfmap_jax.data.overlap import bundled_overlap, overlap_counts
from pfmap_jax.data.readers import data_root, read_trajectories
from pfmap_jax.harness.predict import predict_file

ALL = data_root() / "all"
STEMS = sorted(p.stem for p in ALL.glob("*.txt"))
ANGLE, SHIFT = np.radians(37.0), np.array([120.0, -45.0])  # the example


def _rot(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s], [s, c]])


@pytest.fixture(scope="module")
def zara01():
    """The first 400 frames of crowds_zara01 (the issue's example)."""
    src = read_trajectories(ALL / "crowds_zara01.txt")
    return src[src["frame"] < 400].reset_index(drop=True)


def _move(df, *, angle=0.0, shift=(0.0, 0.0), mirror=False, scale=1.0, noise=0.0, frames=0, relabel=False):
    rng = np.random.default_rng(7)
    xy = df[["x", "y"]].to_numpy() * ([1.0, -1.0] if mirror else 1.0)
    xy = (xy @ _rot(angle).T + shift + rng.normal(0.0, noise, xy.shape)) * scale
    out = df.assign(x=xy[:, 0], y=xy[:, 1], frame=df["frame"] + frames)
    if relabel:
        ids = out["agent_id"].unique()
        out["agent_id"] = out["agent_id"].map(dict(zip(ids, rng.permutation(len(ids)) + 9000.0)))
    return out.sort_values(["frame", "agent_id"], kind="stable").reset_index(drop=True)


MOVES = {
    "rotated_and_translated": dict(angle=ANGLE, shift=SHIFT),
    "mirrored": dict(mirror=True, angle=1.0, shift=(3.0, -4.0)),
    "centimetres": dict(scale=100.0, angle=0.3),
    "millimetres": dict(scale=1000.0, shift=(-20.0, 8.0)),
    "frames_shifted": dict(frames=123457, angle=ANGLE),
    "agents_renumbered": dict(relabel=True, angle=-2.0),
    "noise_3cm": dict(noise=0.03, angle=ANGLE, shift=SHIFT),
    "everything_at_once": dict(angle=-2.2, shift=(-50.0, 7.0), mirror=True, scale=100.0, noise=0.03, frames=-777,
                               relabel=True),
}


def _eligible(df) -> int:
    """Agents the rule can match at all: at least 8 distinct positions."""
    return int((df.drop_duplicates(["agent_id", "x", "y"]).groupby("agent_id").size() >= 8).sum())


@pytest.mark.parametrize("move", sorted(MOVES))
def test_a_moved_copy_is_recognised(zara01, move):
    moved = _move(zara01, **MOVES[move])
    counts = overlap_counts(moved)
    assert counts["stem"].tolist() == ["crowds_zara01"], counts
    assert counts["agents"].iloc[0] >= 0.9 * _eligible(zara01)


def test_a_subset_of_agents_or_frames_is_recognised(zara01):
    s3 = read_trajectories(ALL / "students003.txt")
    parts = {
        "students003": [s3[s3["agent_id"].isin(s3["agent_id"].unique()[40:45])],  # five agents, all their frames
                        s3[(s3["frame"] >= 3000) & (s3["frame"] < 3200)]],  # 20 frames from the middle
        "crowds_zara01": [zara01[zara01["agent_id"].isin(zara01["agent_id"].unique()[:3])]],  # three agents
    }
    for stem, dfs in parts.items():
        for part in dfs:
            assert bundled_overlap(_move(part, angle=ANGLE, shift=SHIFT, relabel=True)) == [stem]


@pytest.mark.parametrize("stem", STEMS)
def test_no_other_bundled_sequence_is_found_in_one(stem):
    """False positives: each bundled sequence, compared with the other seven only, matches none
    of them (a user's genuinely new file must not be flagged)."""
    df = read_trajectories(ALL / f"{stem}.txt")
    assert overlap_counts(df, exclude=(stem,)).empty
    assert bundled_overlap(_move(df, angle=ANGLE, shift=SHIFT), exclude=(stem,)) == []


# Parts of two or three agents that have look-alikes in another sequence: found by trying every
# third agent of each sequence with its next one or two (moved at random, compared with the other
# seven) with one rule of stage 2 off. Without MIN_AGENTS the first two are flagged, without the
# unit scale the next two and the last, with CHECK_FRACTION at 0.3 the last two (none with all).
LOOKALIKES = [("biwi_hotel", 102, 3, False, 0.982), ("crowds_zara01", 36, 2, False, 0.796),
              ("biwi_eth", 9, 3, False, 3.38), ("biwi_hotel", 147, 3, True, 1.044),
              ("crowds_zara01", 0, 3, False, 3.501), ("crowds_zara02", 36, 3, False, 1.953)]


@pytest.mark.parametrize("stem, first, n, mirror, angle", LOOKALIKES)
def test_look_alikes_are_not_flagged(stem, first, n, mirror, angle):
    df = read_trajectories(ALL / f"{stem}.txt")
    part = df[df["agent_id"].isin(df["agent_id"].unique()[first:first + n])]
    assert bundled_overlap(_move(part, mirror=mirror, angle=angle, shift=(3.0, 4.0)), exclude=(stem,)) == []


def _predict(path, method, out):
    rep = predict_file(path, out, method=method)
    rows = [json.loads(ln)["track"] for ln in out.read_text().splitlines() if ln.startswith('{"track"')]
    return rep, np.array([[r["x"], r["y"]] for r in rows]).reshape(rep.windows, -1, 2)


ROUND = 2 * np.sqrt(2) * 5e-5  # both files' predictions are written with 4 decimals


@pytest.mark.parametrize("method", ["linear", "cvm", pytest.param("simk", marks=pytest.mark.slow),
                                    pytest.param("pfmap", marks=pytest.mark.slow)])
def test_predictions_move_with_a_rotated_and_translated_copy(zara01, method, tmp_path):
    """predict on the file and on it rotated by 37 degrees and shifted by (120, -45) m: with the
    rotation undone the predictions agree to the output's rounding (measured: 1.3e-4 m for all
    four; before the guard saw through the motion, simk moved by up to 4.5 m and pfmap 1.9 m).
    simk and pfmap are slow (about 30 s each, their compilation): ``-m slow``."""
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    zara01.to_csv(a, sep=" ", header=False, index=False, float_format="%.17g")
    _move(zara01, angle=ANGLE, shift=SHIFT).to_csv(b, sep=" ", header=False, index=False, float_format="%.17g")
    ra, pa = _predict(a, method, tmp_path / "a.ndjson")
    rb, pb = _predict(b, method, tmp_path / "b.ndjson")
    back = (pb - SHIFT) @ _rot(ANGLE)  # R^T (y - t), row vectors
    assert ra.windows == rb.windows > 200
    assert np.abs(back - pa).max() <= ROUND + 1e-9
    assert ra.excluded == rb.excluded == (("crowds_zara01",) if method in ("simk", "pfmap") else ())


def test_no_bundled_sequence_in_random_walks():
    """Pedestrian-like random walks, as they are and moved: nothing found."""
    rng = np.random.default_rng(3)
    n, steps = 400, 30
    head = rng.uniform(0, 2 * np.pi, n)
    turn = np.cumsum(rng.normal(0, 0.15, (n, steps)), axis=1) + head[:, None]
    pos = rng.uniform(0, 15, (n, 1, 2)) + np.cumsum(0.5 * np.stack([np.cos(turn), np.sin(turn)], -1), axis=1)
    frame = rng.integers(0, 300, n)[:, None] * 10 + 10 * np.arange(steps)
    walks = pd.DataFrame({"frame": frame.ravel(), "agent_id": np.repeat(np.arange(n, dtype=float), steps),
                          "x": pos[..., 0].ravel(), "y": pos[..., 1].ravel()})
    assert overlap_counts(walks).empty and overlap_counts(_move(walks, angle=1.0, scale=100.0)).empty
