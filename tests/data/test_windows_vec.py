"""The vectorised ``windows_from_frame`` / ``iter_windows`` against the loop version
(``tests/data/windows_ref.py``), bit for bit: every field, dtype and the sign of zero.

The default suite checks three bundled files and the hand-built and random cases; the
sweep over every bundled file, horizon, protocol and mode is ``-m slow``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pfmap_jax.data.readers import bundled_obstacles, data_root, file_stem, read_trajectories
from pfmap_jax.data.windows import WindowConfig, concat, iter_windows
from pfmap_jax.data.windows import windows_from_frame as windows_from_frame_vec
from test_windows import _table, hand_file
from windows_ref import windows_from_frame

FILES = sorted(str(p) for part in ("all", "train", "val") for p in (data_root() / part).glob("*.txt"))
QUICK = [str(data_root() / "all" / f"{s}.txt") for s in ("biwi_hotel", "crowds_zara01", "uni_examples")]


def assert_same(a, b):
    assert type(a) is type(b)
    for name, x, y in zip(a._fields, a, b):
        x, y = np.asarray(x), np.asarray(y)
        assert x.dtype == y.dtype, (name, x.dtype, y.dtype)
        assert x.shape == y.shape, (name, x.shape, y.shape)
        assert np.array_equal(x, y), name
        if x.dtype != object:  # bit for bit (the sign of zero too)
            assert x.tobytes() == y.tobytes(), name


def _check_file(path, pred_len, protocol, future):
    df = read_trajectories(path)
    cfg = WindowConfig(pred_len=pred_len, protocol=protocol)
    stem = file_stem(path)
    obst = bundled_obstacles(stem)
    ref = windows_from_frame(df, cfg, name=stem, obstacles=obst, future=future)
    new = windows_from_frame_vec(df, cfg, name=stem, obstacles=obst, future=future)
    assert new.size == ref.size > 0
    assert_same(ref, new)
    if future and pred_len == 12 and protocol == "sgan":  # streaming, once per file
        parts = list(iter_windows(df, cfg, chunk=997, name=stem, obstacles=obst, future=future))
        assert all(p.size <= 997 for p in parts)
        assert_same(ref, concat(parts))


@pytest.mark.parametrize("path", QUICK, ids=lambda p: Path(p).stem)
@pytest.mark.parametrize("protocol,future", [("sgan", True), ("single", True), ("sgan", False)])
def test_bundled_files_bit_identical(path, protocol, future):
    _check_file(path, 12, protocol, future)


@pytest.mark.slow
@pytest.mark.parametrize("path", FILES, ids=lambda p: f"{Path(p).parent.name}/{Path(p).stem}")
@pytest.mark.parametrize("pred_len", [8, 12])
@pytest.mark.parametrize("protocol", ["sgan", "single"])
@pytest.mark.parametrize("future", [True, False])
def test_every_bundled_file_bit_identical(path, pred_len, protocol, future):
    _check_file(path, pred_len, protocol, future)


def _cases():
    """Hand-built tables: the loop version's own test cases and edge cases."""
    rows = [(0, 1, 0.0, 0.0), (10, 1, 0.0, 1.0)] + [(fr, 1, 0.0, 1.0) for fr in range(20, 80, 10)]
    rows += [(fr, 2, 5.0, fr / 10.0) for fr in range(0, 80, 10)]
    yield "hand", hand_file()
    yield "stationary", _table(rows)
    yield "lone", _table([(fr, 1, fr / 10.0, 0.0) for fr in range(0, 40, 10)])
    yield "one_row", _table([(5, 7, 1.0, 2.0)])
    yield "empty", _table([]).astype({"frame": np.int64, "agent_id": np.float64, "x": float, "y": float})
    # unsorted input, float ids, gaps in an agent's track, frame numbers with holes
    rng = np.random.default_rng(3)
    r = []
    for a in range(9):
        fr = np.sort(rng.choice(np.r_[0:30, 33:60], size=rng.integers(1, 40), replace=False))
        for t in fr:
            r.append((int(t) * 10, a + 0.5, float(rng.integers(0, 4)), float(rng.integers(0, 4))))
    df = _table(r)
    yield "gaps_ties_unsorted", df.iloc[rng.permutation(len(df))].reset_index(drop=True)
    # dense crowd on an integer grid: many exactly equal neighbour distances (tie-breaking)
    r = [(t, a, float((a * 7 + t) % 5), float((a * 3) % 4)) for t in range(14) for a in range(30) if (a + t) % 11]
    yield "grid_ties", _table(r)
    # duplicates of positions, a crowd larger than K
    r = [(t, a, float(a // 3), 0.0) for t in range(20) for a in range(40)]
    yield "coincident", _table(r)


CFGS = [
    WindowConfig(obs_len=2, pred_len=2),
    WindowConfig(obs_len=3, pred_len=2, history_len=4, protocol="single"),
    WindowConfig(obs_len=3, pred_len=1, max_neighbours=2),
    WindowConfig(obs_len=8, pred_len=12, max_neighbours=12),
    WindowConfig(obs_len=4, pred_len=3, max_neighbours=5, history_len=6),
]


@pytest.mark.parametrize("case", list(_cases()), ids=lambda c: c[0])
@pytest.mark.parametrize("cfg", CFGS, ids=lambda c: f"f{c.obs_len}p{c.pred_len}K{c.max_neighbours}L{c.history_len}{c.protocol}")
@pytest.mark.parametrize("future", [True, False])
def test_hand_built_cases(case, cfg, future):
    _, df = case
    obst = (np.array([[0.0, 0.0, 1.0, 1.0], [2.0, -1.0, 3.0, 5.0]]), np.array([[1.0, 1.0, 0.5]]))
    for o in (None, obst):
        ref = windows_from_frame(df, cfg, name="h", obstacles=o, future=future)
        new = windows_from_frame_vec(df, cfg, name="h", obstacles=o, future=future)
        assert_same(ref, new)
        for chunk in (1, 3, 1000):
            parts = list(iter_windows(df, cfg, chunk=chunk, name="h", obstacles=o, future=future))
            assert all(p.size <= chunk for p in parts)
            assert_same(ref, concat(parts))


def test_random_crowds_with_ties():
    """Many small random scenes on a coarse grid (exact distance ties everywhere)."""
    rng = np.random.default_rng(0)
    for it in range(40):
        n_frames, n_agents = int(rng.integers(3, 25)), int(rng.integers(1, 25))
        pres = rng.random((n_frames, n_agents)) < rng.uniform(0.3, 1.0)
        t, a = np.nonzero(pres)
        xy = rng.integers(-3, 4, (len(t), 2)).astype(float)
        df = _table(list(zip((t * 10).tolist(), a.tolist(), xy[:, 0].tolist(), xy[:, 1].tolist())))
        cfg = WindowConfig(obs_len=int(rng.integers(2, 5)), pred_len=int(rng.integers(1, 4)),
                           max_neighbours=int(rng.integers(1, 6)), history_len=int(rng.integers(2, 9)),
                           protocol=["sgan", "single"][it % 2])
        for future in (True, False):
            ref = windows_from_frame(df, cfg, future=future)
            assert_same(ref, windows_from_frame_vec(df, cfg, future=future))
            assert_same(ref, concat(list(iter_windows(df, cfg, chunk=5, future=future))))
