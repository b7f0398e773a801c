"""TrajNet++ scenes end to end, checked with TrajNet++'s own package (trajnetplusplustools):
``pfmap predict`` on a TrajNet++-style test file cut from a bundled sequence (tests/data/trajnet_files.py)
writes predictions its ``Reader`` reads and its evaluator's rules accept, and ``pfmap score`` on
them equals its ``metrics.average_l2`` / ``final_l2`` / Col-II on every scene's primary."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

trajnet = pytest.importorskip("trajnetplusplustools")

from pfmap_jax.cli import main  # noqa: E402
from pfmap_jax.data.formats import read_tracks  # noqa: E402
from pfmap_jax.data.rates import to_model_rate  # noqa: E402
from pfmap_jax.data.readers import data_root, read_trajectories  # noqa: E402
from pfmap_jax.data.scenes import plan_scenes, scene_windows  # noqa: E402
from pfmap_jax.data.windows import WindowConfig  # noqa: E402
from pfmap_jax.harness.predict import predict_file  # noqa: E402
from pfmap_jax.harness.score import SCENES, score_file  # noqa: E402
from trajnet_files import OBS, PRED, write_files  # noqa: E402

ZARA01 = data_root() / "all" / "crowds_zara01.txt"


@pytest.fixture(scope="module")
def zara(tmp_path_factory):
    """The first 80 frames of crowds_zara01 cut into TrajNet++ scenes (frame step 10, as
    TrajNet++'s ETH/UCY files), and cvm's predictions of every scene's primary (k = 1, and
    k = 3 samples) and, with --neighbours, of every agent of each scene."""
    d = tmp_path_factory.mktemp("trajnet")
    src = read_trajectories(ZARA01)
    scenes = write_files(src[src["frame"] < 800], d / "test.ndjson", d / "private.ndjson")
    notes = []
    predict_file(d / "test.ndjson", d / "cvm.ndjson", method="cvm", note=notes.append)
    predict_file(d / "test.ndjson", d / "cvm_nb.ndjson", method="cvm", neighbours=True, note=notes.append)
    predict_file(d / "test.ndjson", d / "cvm3.ndjson", method="cvm", samples=3, seed=1)
    return d, scenes, notes


def _evaluate(truth, pred, pred_length=PRED, obs_length=OBS, col=False):
    """TrajNet++'s evaluator (trajnetplusplusbaselines evaluator/trajnet_evaluator.py), reduced to what
    is compared here: scenes paired by position, the primary's prediction 0 of the same scene_id,
    its frames equal to the truth's last pred_length, ADE / FDE / Col-II (appended to ``col``
    when a list is given: TrajNet++'s collision loop is slow), and whether every
    neighbour of the truth (drop_post_obs) is predicted, the condition of its Col-I."""
    gt = trajnet.Reader(str(truth), scene_type="paths")
    pr = trajnet.Reader(str(pred), scene_type="paths")
    gt_scenes, pr_scenes = list(gt.scenes()), [s for _, s in pr.scenes()]
    ade, fde, all_neighbours, n_pred = [], [], True, set()
    for (sid, paths), pred_paths in zip(gt_scenes, pr_scenes, strict=True):
        primary_all = [t for t in pred_paths[0] if t.scene_id == sid]
        others = [[t for t in path if t.scene_id == sid] for path in pred_paths[1:]]
        others = [o for o in others if o]
        n_pred |= {t.prediction_number for t in primary_all}
        primary = [t for t in primary_all if t.prediction_number == 0]
        assert [t.frame for t in paths[0]][-pred_length:] == [t.frame for t in primary], sid
        ade.append(trajnet.metrics.average_l2(paths[0], primary, n_predictions=pred_length))
        fde.append(trajnet.metrics.final_l2(paths[0], primary))
        end = paths[0][obs_length].frame
        truth_nb = [path for path in paths[1:] if path[0].frame < end]
        if col is not False:
            col.append(any(trajnet.metrics.collision(primary, nb, n_predictions=pred_length) for nb in truth_nb))
        all_neighbours &= len(truth_nb) == len(others)
    return np.mean(ade), np.mean(fde), col and np.mean(col), all_neighbours, sorted(n_pred), len(gt_scenes)


def test_trajnet_reads_our_scenes_and_its_metrics_equal_score(zara):
    d, scenes, notes = zara
    assert len(scenes) > 100
    ade, fde, col, all_nb, numbers, n = _evaluate(d / "private.ndjson", d / "cvm.ndjson", col=[])
    sc = score_file(d / "cvm.ndjson", d / "private.ndjson")
    assert sc.protocol == SCENES and sc.scored == sc.truth_windows == n == len(scenes) and sc.k == 1
    assert sc.no_truth == sc.unpredicted == 0 and numbers == [0] and not all_nb  # primaries only
    assert sc.metrics["ade"] == pytest.approx(ade, abs=1e-9)
    assert sc.metrics["fde"] == pytest.approx(fde, abs=1e-9)
    assert sc.metrics["col_gt"] == pytest.approx(col, abs=1e-9)
    assert any("observes 9; the model reads 8" in n for n in notes)


def test_neighbours_and_samples_as_trajnet_wants_them(zara):
    """--neighbours predicts exactly the truth's neighbours of each scene (so TrajNet++ computes
    Col-I), those who left before the last observed frame too, and leaves the primary's
    prediction as it was; --samples 3 gives prediction numbers 0..2, prediction 0 the method's
    own prediction."""
    d, scenes, notes = zara
    one = score_file(d / "cvm.ndjson", d / "private.ndjson")
    ade, _, _, all_nb, numbers, _ = _evaluate(d / "private.ndjson", d / "cvm_nb.ndjson")
    assert all_nb and numbers == [0] and ade == pytest.approx(one.metrics["ade"], abs=1e-9)
    assert any("left their scene before its last observed frame" in n for n in notes)
    ade, _, _, all_nb, numbers, _ = _evaluate(d / "private.ndjson", d / "cvm3.ndjson")
    assert numbers == [0, 1, 2] and not all_nb
    three = score_file(d / "cvm3.ndjson", d / "private.ndjson")
    assert three.k == 3 and three.metrics["ade"] == one.metrics["ade"] == pytest.approx(ade, abs=1e-9)
    assert three.metrics["min_ade_k"] < three.metrics["ade"]
    # the scene rows are the input's, in its order
    head = [json.loads(ln)["scene"] for ln in (d / "cvm3.ndjson").read_text().splitlines() if '"scene"' in ln]
    assert [(s["id"], s["p"], s["s"], s["e"]) for s in head] == [(s["id"], s["p"], s["s"], s["e"]) for s in scenes]


def test_scene_is_predicted_from_its_observed_frames_alone(zara, tmp_path):
    """The private file (every future row present) predicts exactly what the test file predicts:
    rows after a scene's last observed frame are never read."""
    d, _, _ = zara
    predict_file(d / "private.ndjson", tmp_path / "p.ndjson", method="cvm")

    def tracks(path):
        return [ln for ln in path.read_text().splitlines() if ln.startswith('{"track"')]

    assert tracks(tmp_path / "p.ndjson") == tracks(d / "cvm.ndjson")
    # and every field of every window (neighbours, history) is the same, the others' windows too
    got = []
    for path in (d / "test.ndjson", d / "private.ndjson"):
        tr = read_tracks(path)
        table, rate = to_model_rate(tr)
        plan = plan_scenes(path, tr.scenes, table, rate, PRED, 8)
        got.append(scene_windows(table, plan, WindowConfig(), 0, plan.size, neighbours=True))
    for a, b in zip(got[0].batch, got[1].batch):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(got[0].gap, got[1].gap)


def test_frame_step_one(tmp_path):
    """TrajNet++'s synthetic files number frames 1, 2, 3 (step 1 at 2.5 fps): the same scenes,
    frames divided by 10, give the same predictions at frames divided by 10."""
    src = read_trajectories(ZARA01)
    src = src[src["frame"] < 400]
    write_files(src, tmp_path / "t10.ndjson", tmp_path / "p10.ndjson")
    write_files(src, tmp_path / "t1.ndjson", tmp_path / "p1.ndjson", frame_scale=10)
    predict_file(tmp_path / "t10.ndjson", tmp_path / "a.ndjson", method="cvm")
    predict_file(tmp_path / "t1.ndjson", tmp_path / "b.ndjson", method="cvm")
    a = [json.loads(ln) for ln in (tmp_path / "a.ndjson").read_text().splitlines()]
    b = [json.loads(ln) for ln in (tmp_path / "b.ndjson").read_text().splitlines()]
    assert len(a) == len(b) > 300
    for ra, rb in zip(a, b):
        if "track" in ra:
            ta, tb = ra["track"], rb["track"]
            assert ta["f"] == tb["f"] * 10 and (ta["x"], ta["y"], ta["scene_id"]) == (tb["x"], tb["y"], tb["scene_id"])
    ade, *_ = _evaluate(tmp_path / "p1.ndjson", tmp_path / "b.ndjson")
    assert score_file(tmp_path / "b.ndjson", tmp_path / "p1.ndjson").metrics["ade"] == pytest.approx(ade, abs=1e-9)


def _scene_file(path, scenes, tracks):
    with open(path, "w") as fh:
        for sc in scenes:
            fh.write(json.dumps({"scene": {"fps": 2.5, "tag": 0, **sc}}) + "\n")
        for f, p, x, y in tracks:
            fh.write(json.dumps({"track": {"f": f, "p": p, "x": x, "y": y}}) + "\n")
    return path


def _walk(p, frames, y=0.0):
    return [(f, p, 0.04 * f, y) for f in frames]


@pytest.fixture(scope="module")
def bad(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    full = _walk(1, range(0, 210, 10)) + _walk(2, range(0, 90, 10), 1.0)
    return {
        "short": _scene_file(d / "short.ndjson", [{"id": 0, "p": 1, "s": 50, "e": 200}], full),
        "duplicate": _scene_file(d / "dup.ndjson", [{"id": 0, "p": 1, "s": 0, "e": 200}] * 2, full),
        "no_track": _scene_file(d / "none.ndjson", [{"id": 0, "p": 7, "s": 0, "e": 200}], full),
        "gap": _scene_file(d / "gap.ndjson", [{"id": 0, "p": 1, "s": 0, "e": 200}],
                           [t for t in full if t[:2] != (50, 1)]),
        "span": _scene_file(d / "span.ndjson", [{"id": 0, "p": 1, "s": 0, "e": 205}], full),
        "rate": _scene_file(d / "rate.ndjson", [{"id": 0, "p": 1, "s": 0, "e": 200, "fps": 5}], full),
        "good": _scene_file(d / "good.ndjson", [{"id": 0, "p": 1, "s": 0, "e": 200}], full),
        "text": d / "t.txt",
        "dir": d,
    }


CASES = {
    "short": ("short", [], "leaves 4 observed, fewer than 8"),
    "duplicate": ("duplicate", [], "duplicate scene id 0"),
    "no_track": ("no_track", [], "pedestrian 7, who has no track"),
    "gap": ("gap", [], "missing at observed frame(s) 50"),
    "span": ("span", [], "not a whole number of the file's frame steps"),
    "rate": ("rate", [], "needs one frame step to be 0.4 s"),
    "csv_out": ("good", ["--out-csv"], "give --out a .ndjson name"),
    "neighbours_text": ("text", ["--neighbours"], "has no scene rows"),
    "samples_deterministic": ("good", ["--method", "linear", "--samples", "3"], "is deterministic"),
    "samples_text": ("good", ["--samples", "many"], "--samples must be an integer"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_scene_input_is_one_line_and_status_2(case, bad, capsys):
    name, extra, want = CASES[case]
    (bad["dir"] / "t.txt").write_text("0 1 0.0 0.0\n10 1 0.4 0.0\n")
    out = bad["dir"] / ("o.csv" if "--out-csv" in extra else "o.ndjson")
    extra = [e for e in extra if e != "--out-csv"]
    with pytest.raises(SystemExit) as info:
        main(["predict", "--input", str(bad[name]), "--out", str(out)] + extra)
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert info.value.code == 2 and len(lines) == 1 and lines[0].startswith("error: "), err
    assert want in lines[0], lines[0]


def test_score_refuses_a_test_file_as_truth_and_window_predictions(zara, tmp_path, capsys):
    d, _, _ = zara
    predict_file(d / "test.ndjson", tmp_path / "w.ndjson", method="cvm", all_windows=True)
    for pred, truth, want in ((d / "cvm.ndjson", d / "test.ndjson", "score against its test_private file"),
                              (tmp_path / "w.ndjson", d / "private.ndjson", "(predictions of windows: pass --all-windows)")):
        with pytest.raises(SystemExit) as info:
            main(["score", "--pred", str(pred), "--truth", str(truth)])
        err = capsys.readouterr().err
        assert info.value.code == 2 and want in err and len(err.strip().splitlines()) == 1, err
    assert score_file(tmp_path / "w.ndjson", d / "private.ndjson", all_windows=True).scored > 0


@pytest.mark.slow
def test_window_predictions_with_samples(zara, tmp_path):
    """--samples without scenes: a sample column 0..2, sample 0 the prediction without samples,
    and score reads the k = 3 (slow: the sampler compiles for another batch shape)."""
    d, _, _ = zara
    predict_file(d / "test.ndjson", tmp_path / "one.csv", method="cvm", all_windows=True)
    predict_file(d / "test.ndjson", tmp_path / "three.csv", method="cvm", all_windows=True, samples=3)
    one, three = pd.read_csv(tmp_path / "one.csv"), pd.read_csv(tmp_path / "three.csv")
    assert sorted(three["sample"].unique()) == [0, 1, 2]
    first = three[three["sample"] == 0].drop(columns="sample").reset_index(drop=True)
    pd.testing.assert_frame_equal(first, one)
    assert score_file(tmp_path / "three.csv", d / "private.ndjson", all_windows=True).k == 3
