"""pfmap predict (formats, rates, streaming, the self-matching guard) and pfmap score."""
from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest

from pfmap_jax import methods
from pfmap_jax.cli import main
from pfmap_jax.data.readers import data_root, read_trajectories, split_files
from pfmap_jax.data.windows import WindowConfig, fingerprint, scene_batch, scene_others, windows_from_frame
from pfmap_jax.data.writers import write_ndjson, write_predictions_csv
from pfmap_jax.errors import DataError
from pfmap_jax.harness.agent_scores import world_future
from pfmap_jax.harness.agent_scores import score_rows
from pfmap_jax.harness.evaluate import evaluate
from pfmap_jax.harness.metrics import summarize
from pfmap_jax.harness.predict import predict_file
from pfmap_jax.harness.score import score_file

HOTEL = data_root() / "all" / "biwi_hotel.txt"
ZARA01 = data_root() / "all" / "crowds_zara01.txt"
ROUND = np.sqrt(2) * 5e-5  # the CSV's 4 decimals move a point by at most this


def _write_text(path, df):
    df.to_csv(path, sep=" ", header=False, index=False, float_format="%.17g")
    return path


K = 3  # samples per window of the k > 1 files
SAMPLED = ("cvm", "pfmap")  # methods whose k > 1 file is scored
# score vs evaluate's scoring on the same values: float64 both, but score's best-of-k in float32
TIGHT = {"n": 0, "ade": 1e-9, "fde": 1e-9, "success_1_2s": 0, "success_final": 0, "min_ade_k": 1e-6,
         "min_fde_k": 1e-6, "col_gt": 0}


@pytest.fixture(scope="module")
def hotel_runs(tmp_path_factory):
    """predict (cvm, simk, pfmap, pfmap_plus; and K samples per window of cvm and pfmap) on the
    bundled hotel test file, and evaluate on the same scene (pfmap_plus: ``_reference_row``)."""
    d = tmp_path_factory.mktemp("hotel")
    # no --obstacles: predict gives the file hotel's bundled map, as evaluate gives its windows
    reps = {m: predict_file(HOTEL, d / f"{m}.csv", method=m) for m in ("cvm", "simk", "pfmap", "pfmap_plus")}
    for m in SAMPLED:
        predict_file(HOTEL, d / f"{m}_k{K}.csv", method=m, samples=K, seed=0)
    ev = evaluate(["cvm", "simk", "pfmap"], ["hotel"], [12], progress=False)
    return d, reps, ev


def _reference_row(ev, m, batch, window):
    """evaluate's row of method ``m`` on hotel. pfmap_plus takes the leave-one-scene-out values of
    the scene it is evaluated on, and with no scene (predict on a file) the pooled ones: its row
    is evaluate's scoring of the pooled model's predictions of hotel's test windows."""
    if m != "pfmap_plus":
        return ev.table[(ev.table.scene == "hotel") & (ev.table.method == m)].iloc[0]
    world = methods.make(m, methods.Context(window=window)).predict(batch).world
    return _evaluate_scores(batch, world[:, None], window)


def _read_back(path, batch, k):
    """The predictions of ``path`` (predict's CSV) for the windows of ``batch``, in its order:
    [B, k, p, 2] (the file's 4-decimal values)."""
    df = pd.read_csv(path)
    if "sample" not in df:
        df = df.assign(sample=0)
    df = df.sort_values(["agent_id", "start_frame", "sample", "step"])
    keys = df[["agent_id", "start_frame"]].drop_duplicates().reset_index(drop=True)
    where = {(a, f): i for i, (a, f) in enumerate(zip(keys["agent_id"], keys["start_frame"]))}
    p = int(df["step"].max())
    xy = df[["x", "y"]].to_numpy().reshape(len(keys), k, p, 2)
    return xy[[where[(a, f)] for a, f in zip(batch.agent_id, batch.start_frame)]]


def _evaluate_scores(batch, pred, window):
    """Every column of ``score`` computed by evaluate's own scoring (``score_rows``) from the
    predictions ``pred [B, k, p, 2]`` (prediction 0 the single one)."""
    k = pred.shape[1]
    rows = score_rows(batch, pred[:, 0], pred, k=k, s=k, others=scene_others("hotel", "test", window))
    out = summarize(pred[:, 0], world_future(batch))
    out.update(min_ade_k=rows.min_ade_k.mean(), min_fde_k=rows.min_fde_k.mean(), col_gt=rows.col_gt.mean())
    return out


def test_score_of_predict_equals_evaluate(hotel_runs):
    """Required: scoring predict's output on a bundled test file gives evaluate's numbers on the
    same windows, every column, for the baselines and both models. The self-matching guard
    took biwi_hotel out of predict's database, which leaves every bundled training file but
    biwi_hotel's: exactly hotel's leave-one-out training split (tests/methods/test_leakage.py checks the
    file lists), so the matching methods match against the same database. The file's 4 decimals
    move a point by at most ROUND (and may move a 0.8 m success or a 0.2 m collision test): on
    the values read back from the file, score and evaluate's scoring agree to float rounding."""
    d, reps, ev = hotel_runs
    window = WindowConfig(pred_len=12)
    batch = scene_batch("hotel", "test", window)
    for m, rep in reps.items():
        assert rep.excluded == (("biwi_hotel",) if m in ("simk", "pfmap") else ()), m  # the matching methods
        sc = score_file(d / f"{m}.csv", HOTEL)
        row = _reference_row(ev, m, batch, window)
        assert sc.k == 1 and sc.scored == sc.truth_windows == row["n"] == ev.samples[("hotel", 12)]
        assert sc.fingerprint == ev.fingerprints[("hotel", 12)] == fingerprint(batch, window)
        assert sc.no_truth == rep.windows - sc.scored and sc.unpredicted == 0
        assert set(sc.metrics) == {"n", "ade", "fde", "success_1_2s", "success_final", "min_ade_k", "min_fde_k",
                                   "col_gt"}
        for c, ref in (("ade", "ade"), ("fde", "fde"), ("min_ade_k", "ade"), ("min_fde_k", "fde")):
            assert abs(sc.metrics[c] - row[ref]) <= ROUND, (m, c)  # best of k = 1 is the prediction
        for c in ("success_1_2s", "success_final", "col_gt"):
            assert abs(sc.metrics[c] - row[c]) <= 2 / row["n"], (m, c)
        assert row["col_gt"] > 0, m
        read = _read_back(d / f"{m}.csv", batch, 1)
        for c, v in _evaluate_scores(batch, read, window).items():
            assert sc.metrics[c] == pytest.approx(v, rel=TIGHT[c], abs=1e-12), (m, c)


def test_predict_on_a_bundled_file_reads_its_obstacle_map(hotel_runs):
    """predict on hotel's test file, no --obstacles: every window's pfmap_plus prediction is the
    one of evaluate's hotel windows (which carry hotel's obstacle map), to the file's 4
    decimals; the note says which map, and the map decides some windows."""
    d, reps, _ = hotel_runs
    window = WindowConfig(pred_len=12)
    batch = scene_batch("hotel", "test", window)
    assert batch.seg_mask.any(axis=1).all()
    world = methods.make("pfmap_plus", methods.Context(window=window)).predict(batch).world
    read = _read_back(d / "pfmap_plus.csv", batch, 1)[:, 0]
    np.testing.assert_allclose(read, world, rtol=0, atol=5.01e-5)
    assert any("obstacle map biwi_hotel.map.xml" in n for n in reps["pfmap_plus"].notes)
    bare = methods.make("pfmap_plus", methods.Context(window=window)).predict(
        batch._replace(seg_mask=np.zeros_like(batch.seg_mask), circ_mask=np.zeros_like(batch.circ_mask))).world
    assert np.abs(bare - world).max() > 0.1


@pytest.mark.parametrize("m", SAMPLED)
def test_score_of_predict_with_samples_equals_evaluate(hotel_runs, m):
    """A file of K samples per window (prediction 0 is the one written without samples,
    predict's documented rule): score's every column equals evaluate's scoring of the file's
    values (best of K, Col-II over the K)."""
    d, _, _ = hotel_runs
    window = WindowConfig(pred_len=12)
    batch = scene_batch("hotel", "test", window)
    sc = score_file(d / f"{m}_k{K}.csv", HOTEL)
    assert sc.k == K and sc.scored == batch.size
    read = _read_back(d / f"{m}_k{K}.csv", batch, K)
    np.testing.assert_array_equal(read[:, 0], _read_back(d / f"{m}.csv", batch, 1)[:, 0])
    ref = _evaluate_scores(batch, read, window)
    assert ref["min_ade_k"] < ref["ade"] - 0.01  # the samples do spread: best of K is not prediction 0
    for c, v in ref.items():
        assert sc.metrics[c] == pytest.approx(v, rel=TIGHT[c], abs=1e-12), (m, c)


def test_ndjson_copy_predicts_the_same(hotel_runs, tmp_path):
    """Target: predict on an ndjson copy of a text file gives the same predictions (every
    window: write_ndjson's copy has a scene row per agent spanning its track)."""
    d, _, _ = hotel_runs
    nd = tmp_path / "hotel.ndjson"
    write_ndjson(nd, read_trajectories(HOTEL))
    rep = predict_file(nd, tmp_path / "simk.csv", method="simk", all_windows=True)
    assert rep.excluded == ("biwi_hotel",)
    assert (tmp_path / "simk.csv").read_text() == (d / "simk.csv").read_text()
    # and ndjson predictions score like the CSV ones
    predict_file(nd, tmp_path / "cvm.ndjson", method="cvm", all_windows=True)
    a, b = score_file(tmp_path / "cvm.ndjson", HOTEL), score_file(d / "cvm.csv", HOTEL)
    assert a.metrics == pytest.approx(b.metrics, abs=ROUND) and a.fingerprint == b.fingerprint


def test_10hz_file_predicts_like_its_2p5hz_track(tmp_path):
    """Target: a 10 Hz file with --fps 10 gives cvm predictions equal to 1e-6 m to those of the
    same track at 2.5 Hz (the 10 Hz file: each gap-free step split into 4 by linear interpolation)."""
    src = read_trajectories(ZARA01)
    src = src[src["frame"] < 3000]
    rows = []
    for a, g in src.groupby("agent_id"):
        f, x, y = g["frame"].to_numpy(), g["x"].to_numpy(), g["y"].to_numpy()
        for i in range(len(f)):
            rows.append((f[i] * 4 // 10, a, x[i], y[i]))
            if i + 1 < len(f) and f[i + 1] - f[i] == 10:
                for q in (1, 2, 3):
                    rows.append((f[i] * 4 // 10 + q, a, x[i] + (x[i + 1] - x[i]) * q / 4, y[i] + (y[i + 1] - y[i]) * q / 4))
    fast = pd.DataFrame(rows, columns=["frame", "agent_id", "x", "y"]).sort_values(["frame", "agent_id"])
    p10, p25 = _write_text(tmp_path / "z10.txt", fast), _write_text(tmp_path / "z25.txt", src)
    notes = []
    predict_file(p10, tmp_path / "a.csv", fps=10, note=notes.append)
    predict_file(p25, tmp_path / "b.csv")
    assert any("resampled from 10 to 2.5 samples per second" in n for n in notes)
    a, b = pd.read_csv(tmp_path / "a.csv"), pd.read_csv(tmp_path / "b.csv")
    assert len(a) == len(b) > 1000
    np.testing.assert_array_equal(a[["agent_id", "step"]], b[["agent_id", "step"]])
    np.testing.assert_array_equal(a["frame"], b["frame"] * 4 // 10)  # the 10 Hz file's own numbering
    np.testing.assert_array_equal(a["start_frame"], b["start_frame"] * 4 // 10)
    assert np.abs(a[["x", "y"]].to_numpy() - b[["x", "y"]].to_numpy()).max() <= 1e-6


@pytest.mark.slow
def test_self_matching_guard_on_a_relabelled_shifted_copy(tmp_path, capsys):
    """A part of a bundled sequence with new ids and shifted frames, under an innocent name:
    its sequence leaves the database (stderr says so), and the predictions are those of a
    database without it (zara1's leave-one-out training split), not of all training files."""
    src = read_trajectories(ZARA01)
    part = src[src["frame"] < 1500]
    ids = part["agent_id"].unique()
    copy = part.assign(frame=part["frame"] + 70000, agent_id=part["agent_id"].map(dict(zip(ids, ids[::-1] + 900.0))))
    path = _write_text(tmp_path / "my_street.txt", copy.sort_values(["frame", "agent_id"]))
    with pytest.raises(SystemExit) as info:
        main(["predict", "--input", str(path), "--method", "sim1", "--out", str(tmp_path / "p.csv")])
    assert info.value.code == 0
    err = capsys.readouterr().err
    assert "holds tracks of bundled sequence(s) crowds_zara01" in err and "leave the database of sim1" in err
    got = pd.read_csv(tmp_path / "p.csv")
    window = WindowConfig(pred_len=12)
    batch = windows_from_frame(copy, window, future=False)
    want = methods.make("sim1", methods.Context(window=window, scene="zara1"))(batch)
    np.testing.assert_allclose(got[["x", "y"]].to_numpy(), want.reshape(-1, 2), atol=ROUND)
    leaky = methods.make("sim1", methods.Context(window=window))(batch)  # all files: it finds itself
    assert np.abs(leaky.reshape(-1, 2) - want.reshape(-1, 2)).max() > 0.1
    assert split_files("zara1", "test") == [ZARA01]


def test_streamed_chunks_write_the_same_file(tmp_path):
    """Chunks of 97 windows give the same rows; the values to float32 rounding (XLA's code for
    another batch shape may differ in the last bit, which can flip a 4th decimal)."""
    a = predict_file(ZARA01, tmp_path / "a.csv", method="linear", chunk=97)
    b = predict_file(ZARA01, tmp_path / "b.csv", method="linear")
    assert a.windows == b.windows > 97 * 10 and a.rows == b.rows
    x, y = pd.read_csv(tmp_path / "a.csv"), pd.read_csv(tmp_path / "b.csv")
    pd.testing.assert_frame_equal(x.drop(columns=["x", "y"]), y.drop(columns=["x", "y"]))
    assert np.abs(x[["x", "y"]].to_numpy() - y[["x", "y"]].to_numpy()).max() <= 1.01e-4


# ------------------------------------------------------------------------------ score


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """Two agents walking side by side, 1 m apart, 20 frames: one sgan window at p = 12."""
    d = tmp_path_factory.mktemp("tiny")
    rows = [(10 * t, a, 0.4 * t, float(a)) for t in range(20) for a in (1, 2)]
    truth = _write_text(d / "truth.txt", pd.DataFrame(rows, columns=["frame", "agent_id", "x", "y"]))
    return d, truth


def _truth_fut(truth):
    batch = windows_from_frame(read_trajectories(truth), WindowConfig(pred_len=12))
    return batch, world_future(batch)


def test_min_of_k_and_col_gt_by_hand(tiny):
    d, truth = tiny
    batch, fut = _truth_fut(truth)
    assert batch.size == 2 and list(batch.agent_id) == [1, 2]
    wrong = fut + np.array([0.0, 0.5])  # 0.5 m to the side: ADE 0.5
    onto = fut[::-1]  # each agent walks on the other's true path: a collision with it
    pred = np.stack([np.stack([wrong[0], fut[0]]), np.stack([onto[1], wrong[1]])])  # [2, k=2, 12, 2]
    write_predictions_csv(d / "k2.csv", pred, batch.agent_id, batch.start_frame, batch.start_frame + 70, 10)
    sc = score_file(d / "k2.csv", truth)
    assert sc.k == 2 and sc.scored == 2
    # sample 0: agent 1 off by 0.5 m, agent 2 exactly on agent 1's path, 1 m from its own
    assert sc.metrics["ade"] == pytest.approx((0.5 + 1.0) / 2, abs=ROUND)
    assert sc.metrics["min_ade_k"] == pytest.approx((0.0 + 0.5) / 2, abs=ROUND)
    assert sc.metrics["min_fde_k"] == pytest.approx((0.0 + 0.5) / 2, abs=ROUND)
    # of the 4 samples only agent 2's sample 0 meets the other's true future (0.5 m > 2 x 0.1 m)
    assert sc.metrics["col_gt"] == pytest.approx(1 / 4)


def test_score_counts_predictions_without_truth(tiny):
    d, truth = tiny
    batch, fut = _truth_fut(truth)
    pred = np.concatenate([fut, fut[:1]])
    write_predictions_csv(d / "extra.csv", pred, [1, 2, 1], [0, 0, 10], [70, 70, 80], 10)
    sc = score_file(d / "extra.csv", truth)
    assert (sc.scored, sc.no_truth, sc.unpredicted) == (2, 1, 0) and sc.metrics["ade"] == pytest.approx(0, abs=ROUND)


def _csv(d, name, df):
    df.to_csv(d / name, index=False)
    return d / name


def test_score_refuses_predictions_that_do_not_line_up(tiny):
    d, truth = tiny
    batch, fut = _truth_fut(truth)
    write_predictions_csv(d / "ok.csv", fut, batch.agent_id, batch.start_frame, batch.start_frame + 70, 10)
    ok = pd.read_csv(d / "ok.csv")
    cases = {
        "off_grid": (ok.assign(frame=ok["frame"] + np.r_[3, np.zeros(len(ok) - 1, int)]), "not on the frame grid"),
        "shifted": (ok.assign(frame=ok["frame"] + 10), "do not line up with the truth"),
        "missing": (ok.drop(index=5), "has steps missing"),
        "duplicate": (pd.concat([ok, ok.iloc[[3]]]), "duplicate prediction"),
    }
    for name, (df, words) in cases.items():
        with pytest.raises(DataError, match=words):
            score_file(_csv(d, f"{name}.csv", df), truth)
    with pytest.raises(DataError, match="12 steps per window but --horizon is 8"):
        score_file(d / "ok.csv", truth, horizon=8)
    assert score_file(d / "ok.csv", truth, horizon=12).scored == 2


def test_score_with_no_matching_window_is_a_one_line_error_saying_why(tiny, capsys):
    """No predicted window is a window of the truth: exit 2 and one line that says why (start
    frames off the truth's grid, agents it does not hold, another horizon); when only some do
    not match, they are counted and scored windows are scored as before."""
    d, truth = tiny
    batch, fut = _truth_fut(truth)
    ok = d / "ok3.csv"
    write_predictions_csv(ok, fut, batch.agent_id, batch.start_frame, batch.start_frame + 70, 10)
    base = pd.read_csv(ok)
    cases = {
        "offgrid": (base.assign(start_frame=base["start_frame"] + 5), "none of the truth's"),
        "agents": (base.assign(agent_id=base["agent_id"] + 100), "agents the truth does not hold"),
        "horizon": (base.assign(start_frame=base["start_frame"] + 10, frame=base["frame"] + 10),
                    "fewer than p = 12 future frames (at most 11: another --horizon)"),
    }
    for name, (df, words) in cases.items():
        path = _csv(d, f"nomatch_{name}.csv", df)
        with pytest.raises(DataError, match=r"no predicted window is a sgan window .* nothing to score: 2 "):
            score_file(path, truth)
        with pytest.raises(SystemExit) as code:
            main(["score", "--pred", str(path), "--truth", str(truth)])
        err = capsys.readouterr().err.strip()
        assert code.value.code == 2 and err.startswith("error:") and "\n" not in err and words in err, (name, err)
    some = _csv(d, "some.csv", pd.concat([base, cases["agents"][0]]))
    with pytest.raises(SystemExit) as code:
        main(["score", "--pred", str(some), "--truth", str(truth)])
    out = capsys.readouterr()
    assert code.value.code == 0 and "2 of 2 truth windows scored" in out.out
    assert "2 predicted windows have no ground truth" in out.out
    assert "2 predicted window(s) have no ground truth: 2 are of agents the truth does not hold" in out.err


def _counts(n):  # pfmap_plus's diagnostic fields, with made-up counts
    from pfmap_jax.models.common import Diagnostics

    return Diagnostics(n=n, blocked_start=0, goal_unreached=3, scaled=10, dest_outside_unscaled=4, dest_outside_grid=2,
                       truncated=0, nonfinite_fallback=0, max_iterations=40)


def test_predict_summarises_the_diagnostics_in_one_readable_line(tmp_path, monkeypatch, capsys):
    """pfmap predict said its method's diagnostics as one ``note: name = value`` line per field
    (nine for pfmap_plus); now one line in words. cvm's predictions stand in for pfmap_plus's
    (its compilation takes tens of seconds), with pfmap_plus's diagnostic fields."""
    from pfmap_jax.harness import predict as hp

    real = hp.make_method

    class Reporting:
        def __init__(self, ctx):
            self.inner = real("cvm", ctx)
            self.context = self.inner.context

        def predict(self, batch):
            return self.inner.predict(batch)._replace(diagnostics=_counts(batch.size))

    monkeypatch.setattr(hp, "make_method", lambda name, ctx: Reporting(ctx))
    part = read_trajectories(ZARA01).query("frame < 2000")
    src = _write_text(tmp_path / "z.txt", part)
    with pytest.raises(SystemExit) as code:
        main(["predict", "--input", str(src), "--method", "pfmap_plus", "--chunk", "200", "--out",
              str(tmp_path / "p.csv")])
    err = capsys.readouterr().err.splitlines()
    assert code.value.code == 0 and not [ln for ln in err if re.match(r"note: \w+ = ", ln)], err
    n = len(pd.read_csv(tmp_path / "p.csv").drop_duplicates(["agent_id", "start_frame"]))
    summary = [ln for ln in err if ln.startswith("note: pfmap_plus on ")]
    assert summary == [
        f"note: pfmap_plus on {n} windows: {3 * -(-n // 200)} paths that end short of the goal, at the best reachable "
        f"cell ({3 * -(-n // 200) / n:.0%}); {10 * -(-n // 200)} grids scaled up so that the destination fits "
        f"({10 * -(-n // 200) / n:.0%}); {4 * -(-n // 200)} destinations beyond the unscaled grid "
        f"({4 * -(-n // 200) / n:.0%}); {2 * -(-n // 200)} destinations outside the grid, clipped into it "
        f"({2 * -(-n // 200) / n:.0%}); no blocked starts, truncated paths, non-finite predictions; at most 40 "
        f"relaxation sweeps"]
