"""Windowing and agent frames (file validation: test_tracks.py, the CLI's: tests/cli)."""
import numpy as np
import pandas as pd

from pfmap_jax.data.windows import WindowConfig, fingerprint, windows_from_frame
from pfmap_jax.types import to_local, to_world


def _table(rows):
    return pd.DataFrame(rows, columns=["frame", "agent_id", "x", "y"])


def hand_file():
    """Frames 0..50 step 10 (6 frames). Agent 1 in all, agent 2 in frames 0-40,
    agent 3 in frames 10-50, agent 4 only in frame 20 (never fully present)."""
    rows = []
    for k, fr in enumerate(range(0, 60, 10)):
        rows.append((fr, 1, float(k), 0.0))
        if fr <= 40:
            rows.append((fr, 2, float(k), 2.0))
        if fr >= 10:
            rows.append((fr, 3, 0.0, float(k)))
    rows.append((20, 4, 5.0, 5.0))
    return _table(rows)


def test_windows_by_hand():
    # f=2, p=2 -> windows of 4 frames: starts 0 (frames 0-30), 10 (10-40), 20 (20-50).
    # start 0: agents 1, 2 fully present (3 starts at 10) -> 2 samples
    # start 10: agents 1, 2, 3 -> 3 samples
    # start 20: agents 1, 3 (2 ends at 40) -> 2 samples
    cfg = WindowConfig(obs_len=2, pred_len=2)
    b = windows_from_frame(hand_file(), cfg)
    got = sorted(zip(b.start_frame.tolist(), b.agent_id.tolist()))
    assert got == [(0, 1), (0, 2), (10, 1), (10, 2), (10, 3), (20, 1), (20, 3)]
    # agent 2 in window 0 (observes frames 0, 10) sees agent 1 twice and agent 3 once;
    # agent 4 (frame 20 only) is not a neighbour there
    i = [k for k, (s, a) in enumerate(zip(b.start_frame, b.agent_id)) if s == 0 and a == 2][0]
    assert sorted(b.nbr_mask[i].sum(axis=1).tolist(), reverse=True)[:3] == [2, 1, 0]
    # window 10 observes frames 10, 20: agent 4 (frame 20 only) is a neighbour seen once
    j = [k for k, (s, a) in enumerate(zip(b.start_frame, b.agent_id)) if s == 10 and a == 1][0]
    assert sorted(b.nbr_mask[j].sum(axis=1).tolist(), reverse=True)[:3] == [2, 2, 1]


def test_single_protocol_keeps_lone_agents():
    df = _table([(fr, 1, fr / 10.0, 0.0) for fr in range(0, 40, 10)])
    assert windows_from_frame(df, WindowConfig(obs_len=2, pred_len=2)).size == 0
    b = windows_from_frame(df, WindowConfig(obs_len=2, pred_len=2, protocol="single"))
    assert b.size == 1 and b.start_frame.tolist() == [0]


def test_history_and_nearest_neighbour_distance():
    cfg = WindowConfig(obs_len=2, pred_len=2, history_len=4)
    b = windows_from_frame(hand_file(), cfg)
    k = [i for i, (s, a) in enumerate(zip(b.start_frame, b.agent_id)) if s == 20 and a == 1][0]
    # agent 1's history up to its last observed frame (30): frames 0, 10, 20, 30 -> x 0..3
    world = to_world(b.hist[k][None], b.origin[k][None], b.rotation[k][None])[0]
    np.testing.assert_allclose(world, [[0, 0], [1, 0], [2, 0], [3, 0]], atol=1e-12)
    # nearest other agent: agent 2 at distance 2, except at frame 10 where agent 3 at (0, 1)
    # is sqrt(2) from agent 1 at (1, 0)
    np.testing.assert_allclose(b.hist_nn[k], [2.0, np.sqrt(2.0), 2.0, 2.0])


def test_agent_frame_round_trip_and_heading():
    cfg = WindowConfig(obs_len=2, pred_len=2)
    b = windows_from_frame(hand_file(), cfg)
    world_obs = to_world(b.obs, b.origin, b.rotation)
    np.testing.assert_allclose(to_local(world_obs, b.origin, b.rotation), b.obs, atol=1e-12)
    # local frame: last observed point at origin, first observed point on the negative x axis
    np.testing.assert_allclose(b.obs[:, -1], 0.0, atol=1e-12)
    assert np.all(b.obs[:, 0, 0] < 0) and np.allclose(b.obs[:, 0, 1], 0.0)
    np.testing.assert_allclose(np.einsum("bij,bik->bjk", b.rotation, b.rotation), np.eye(2)[None].repeat(b.size, 0), atol=1e-12)


def test_stationary_agent_takes_heading_from_history():
    rows = [(0, 1, 0.0, 0.0), (10, 1, 0.0, 1.0)] + [(fr, 1, 0.0, 1.0) for fr in range(20, 80, 10)]
    rows += [(fr, 2, 5.0, fr / 10.0) for fr in range(0, 80, 10)]
    cfg = WindowConfig(obs_len=2, pred_len=2, protocol="single")
    b = windows_from_frame(_table(rows), cfg)
    k = [i for i, (s, a) in enumerate(zip(b.start_frame, b.agent_id)) if a == 1 and s == 30][0]
    # agent 1 stands still in frames 30-40; its last real move was +y
    np.testing.assert_allclose(b.rotation[k][:, 0], [0.0, 1.0], atol=1e-12)


def test_fingerprint_changes_with_samples():
    cfg = WindowConfig(obs_len=2, pred_len=2)
    b = windows_from_frame(hand_file(), cfg)
    assert fingerprint(b, cfg) == fingerprint(windows_from_frame(hand_file(), cfg), cfg)
    assert fingerprint(b.take(np.arange(b.size - 1)), cfg) != fingerprint(b, cfg)


def test_prediction_mode_keeps_every_agent():
    cfg = WindowConfig(obs_len=3, pred_len=2)
    b = windows_from_frame(hand_file(), cfg, future=False)
    assert set(b.agent_id.tolist()) == {1, 2, 3, 4}
    four = np.flatnonzero(b.agent_id == 4)
    assert len(four) == 1 and b.obs_steps[four[0]] == 1 and b.start_frame[four[0]] == 20
    assert not b.fut_known.any()
