"""Scoring of predictions and samples (harness.agent_scores, harness.evaluate --samples): chunks of
whole windows, collisions through evaluate against an independent loop reference, best-of-k
and the KDE against direct computations, the per-sample and per-type outputs, the CLI's
bad values, and the neighbours' futures of the windows by hand."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pfmap_jax import methods
from pfmap_jax.cli import main
from pfmap_jax.data.others import track_index, window_of, window_others
from pfmap_jax.data.parsing import COLUMNS
from pfmap_jax.data.readers import file_stem, read_trajectories, split_files
from pfmap_jax.data.windows import WindowConfig, scene_batch, scene_others, windows_from_frame
from pfmap_jax.harness import agent_scores as scoring
from pfmap_jax.harness.agent_scores import world_future
from pfmap_jax.harness.collisions import collisions
from pfmap_jax.harness.distribution import kde_nll
from pfmap_jax.harness.evaluate import PER_SAMPLE_COLUMNS, evaluate
from pfmap_jax.types import to_world
from test_distribution import ref_collision


def _table(rows):
    return pd.DataFrame(rows, columns=list(COLUMNS))


def _rows(path, mask=None):
    return [(t, float(x), float(y)) for t, (x, y) in enumerate(path) if mask is None or mask[t]]


def ref_col_gt(batch, pred, scene, f=8, part="test"):
    """TrajNet++ Col-II per agent and sample [B, k] by loops over the raw files, written from its
    evaluator: a scene's ground truth is every track with a row in the scene's frames, of which
    drop_post_obs keeps those that start before the first predicted frame; so the others of a
    row are every agent with a row in one of its window's f observed frames (the f + p frame
    numbers present in the file from the start frame on), and each is compared with
    ref_collision at the p future frames where it has a row. pred [B, k, p, 2] world."""
    files = {file_stem(p): read_trajectories(p) for p in split_files(scene, part)}
    by_frame, frames = {}, {}
    for stem, df in files.items():
        frames[stem] = sorted(set(df["frame"].tolist()))
        d = by_frame[stem] = {}
        for fr, a, x, y in df.itertuples(index=False):
            d.setdefault(int(fr), {})[float(a)] = (float(x), float(y))
    b, k, p = pred.shape[:3]
    out = np.zeros((b, k), bool)
    for i in range(b):
        stem, fr = batch.scene[i], frames[batch.scene[i]]
        s = fr.index(int(batch.start_frame[i]))
        seen = {a for t in fr[s:s + f] for a in by_frame[stem][t]} - {float(batch.agent_id[i])}
        fut = fr[s + f:s + f + p]
        other_rows = [[(j, *by_frame[stem][t][a]) for j, t in enumerate(fut) if a in by_frame[stem][t]] for a in seen]
        for j in range(k):
            mine = _rows(pred[i, j])
            out[i, j] = any(ref_collision(mine, rows) for rows in other_rows)
    return out


def ref_rates(batch, pred, scene):
    """Col-II and Col-I per agent [B] by loops over agents, the raw file and window mates
    (ref_collision is test_distribution's independent TrajNet++ collision())."""
    gt = ref_col_gt(batch, pred[:, None], scene)[:, 0].astype(float)
    mate = np.zeros(batch.size)
    for i in range(batch.size):
        others = [j for j in range(batch.size) if j != i and batch.scene[j] == batch.scene[i]
                  and batch.start_frame[j] == batch.start_frame[i]]
        mate[i] = any(ref_collision(_rows(pred[i]), _rows(pred[j])) for j in others)
    return gt, mate


def test_window_chunks_hold_whole_windows_and_every_row_once():
    rng = np.random.default_rng(0)
    wid = np.repeat(rng.permutation(40), rng.integers(1, 7, 40))
    wid = wid[rng.permutation(len(wid))]
    for cap in (1, 5, 17, 1000):
        chunks = scoring.window_chunks(wid, cap)
        assert np.array_equal(np.sort(np.concatenate(chunks)), np.arange(len(wid)))
        for c in chunks:
            assert len(c) <= cap or len(set(wid[c])) == 1
            for w in set(wid[c]):
                assert set(np.flatnonzero(wid == w)) <= set(c)


def test_scores_do_not_depend_on_the_chunking(monkeypatch):
    window = WindowConfig(pred_len=12)
    batch = scene_batch("eth", "test", window)
    # k = 4, S = 6 as in test_sampled_columns_equal_direct_computations: the jitted metrics compile once
    smp = methods.make("cvm", methods.Context(window=window, scene="eth")).predict(batch, samples=6, seed=2)
    others = scene_others("eth", "test", window)
    one = scoring.score_rows(batch, smp.world, smp.samples, k=4, s=6, others=others, types=True)
    monkeypatch.setattr(scoring, "_BUDGET", 4 * 16 * 12 * 7)  # chunks of about 7 rows (and pair blocks of 256)
    many = scoring.score_rows(batch, smp.world, smp.samples, k=4, s=6, others=others, types=True)
    for a, b in zip(one, many):  # float32 KDE sums of other chunk shapes round differently (measured 1.03e-6)
        np.testing.assert_allclose(a, b, rtol=1e-5)



def test_kept_chunk_inputs_equal_streamed_ones_and_are_shared_by_methods(monkeypatch):
    window = WindowConfig(pred_len=12)
    batch = scene_batch("eth", "test", window)
    ctx = methods.Context(window=window, scene="eth")
    preds = {n: methods.make(n, ctx)(batch) for n in ("cvm", "linear")}
    others = scene_others("eth", "test", window)
    scoring._CHUNKS.clear()
    kept = {n: scoring.score_rows(batch, w, w[:, None], k=1, s=1, others=others) for n, w in preds.items()}
    assert len(scoring._CHUNKS) == 1  # one batch, its chunks made once for both methods
    monkeypatch.setattr(scoring, "_KEEP", 0)  # stream every chunk, as for a large batch
    scoring._CHUNKS.clear()
    for n, w in preds.items():
        streamed = scoring.score_rows(batch, w, w[:, None], k=1, s=1, others=others)
        for a, b in zip(kept[n], streamed):
            np.testing.assert_array_equal(a, b)
    assert not scoring._CHUNKS
    assert not np.array_equal(kept["cvm"].col_gt, kept["linear"].col_gt)

def test_deterministic_collisions_through_evaluate_equal_a_direct_computation():
    ev = evaluate(["cvm", "linear"], ["eth"], [12], progress=False, per_sample=True, by_type=True)
    window = WindowConfig(pred_len=12)
    batch = scene_batch("eth", "test", window)
    exercised = []
    for name in ("cvm", "linear"):
        pred = methods.make(name, methods.Context(window=window, scene="eth"))(batch)
        gt, mate = ref_rates(batch, pred, "eth")
        row = ev.table[(ev.table.scene == "eth") & (ev.table.method == name)].iloc[0]
        assert row["col_gt"] == pytest.approx(gt.mean()) and row["col_pred"] == pytest.approx(mate.mean())
        assert gt.mean() > 0  # every method comes within 0.2 m of a true neighbour somewhere
        exercised.append(mate.mean() > 0)
        per = ev.per_sample[ev.per_sample.method == name]
        np.testing.assert_array_equal(per["col_gt"].to_numpy(), gt)
        np.testing.assert_array_equal(per["col_pred"].to_numpy(), mate)
        np.testing.assert_array_equal(per["frame"].to_numpy(), batch.start_frame)
        d = np.linalg.norm(pred - world_future(batch), axis=-1)
        np.testing.assert_allclose(per["ade"].to_numpy(), d.mean(axis=1))
        np.testing.assert_allclose(per["min_ade_k"].to_numpy(), d.mean(axis=1))  # k = 1
    assert any(exercised)  # Col-I is exercised (cvm's window mates collide on eth; linear's do not)
    assert list(ev.per_sample.columns) == PER_SAMPLE_COLUMNS
    assert "min_ade_k" not in ev.table  # the sampled columns only with samples
    counts = ev.type_counts[("eth", 12)]
    assert sum(counts.values()) == batch.size
    by = ev.by_type[(ev.by_type.scene == "eth") & (ev.by_type.method == "cvm")]
    assert by["n"].tolist() == [counts[t] for t in (1, 2, 3, 4)]


def test_sampled_columns_equal_direct_computations():
    ev = evaluate(["cvm", "linear"], ["eth"], [12], progress=False, samples=4, nll_samples=6, seed=9)
    window = WindowConfig(pred_len=12)
    batch = scene_batch("eth", "test", window)
    truth = world_future(batch)
    smp = methods.make("cvm", methods.Context(window=window, scene="eth")).sample(batch, 6, seed=9)
    err = np.linalg.norm(smp - truth[:, None], axis=-1)  # [B, 6, p]
    row = ev.table[(ev.table.scene == "eth") & (ev.table.method == "cvm")].iloc[0]
    assert row["k"] == 4
    assert row["min_ade_k"] == pytest.approx(err[:, :4].mean(axis=2).min(axis=1).mean(), rel=1e-5)
    assert row["min_fde_k"] == pytest.approx(err[:, :4, -1].min(axis=1).mean(), rel=1e-5)
    assert row["nll_kde"] == pytest.approx(float(np.mean(kde_nll(smp, truth))), rel=1e-4)
    lin = ev.table[(ev.table.scene == "eth") & (ev.table.method == "linear")].iloc[0]
    assert lin["k"] == 1 and np.isnan(lin["nll_kde"]) and lin["min_ade_k"] == pytest.approx(lin["ade"])
    assert "deterministic" in ev.samplers["linear"] and "rule: min_ade_k" in ev.header()


@pytest.mark.parametrize("args", [["--samples", "0"], ["--samples", "-2"], ["--samples", "1.5"],
                                  ["--samples", "x"], ["--nll-samples", "5"], ["--samples", "3", "--nll-samples", "1"],
                                  ["--samples", "3", "--seed", "-1"]])
def test_cli_bad_sample_counts_exit_2_with_one_line(args, capsys, tmp_path):
    with pytest.raises(SystemExit) as code:
        main(["evaluate", "--scenes", "eth", "--methods", "cvm", "--quiet", "--out", str(tmp_path), *args])
    assert code.value.code == 2
    err = capsys.readouterr().err
    assert err.strip().count("\n") == 0 and err.startswith("error:")
    assert not list(tmp_path.iterdir())  # checked before anything was scored


def test_cli_writes_the_sampled_outputs(tmp_path, capsys):
    with pytest.raises(SystemExit) as code:
        main(["evaluate", "--scenes", "eth", "--methods", "cvm,linear", "--quiet", "--samples", "4", "--nll-samples",
              "6", "--per-sample", "--by-type", "--out", str(tmp_path)])
    assert code.value.code == 0
    out = capsys.readouterr().out
    assert "rule: min_ade_k" in out and "Social-GAN" in out and "types eth" in out
    m = pd.read_csv(tmp_path / "metrics.csv")
    assert {"k", "min_ade_k", "min_fde_k", "nll_kde", "col_gt", "col_pred"} <= set(m.columns)
    # on screen too, not only ADE/FDE: best-of-k and the KDE NLL tables, the values of metrics.csv
    lines, by = out.splitlines(), m.set_index(["scene", "method"])
    best = lines.index(next(ln for ln in lines if "min_ade_k/min_fde_k (m), p = 12" in ln))
    nll = lines.index(next(ln for ln in lines if ln.startswith("nll_kde") and ln.endswith("p = 12")))
    cvm, avg = by.loc[("eth", "cvm")], by.loc[("avg", "cvm")]
    assert lines[best + 2].split() == ["cvm", f"{cvm.min_ade_k:.3f}/{cvm.min_fde_k:.3f}",
                                       f"{avg.min_ade_k:.3f}/{avg.min_fde_k:.3f}"]
    assert lines[nll + 2].split() == ["cvm", f"{cvm.nll_kde:.3f}", f"{avg.nll_kde:.3f}"]
    assert lines[nll + 3].split() == ["linear", "-", "-"]  # deterministic: k = 1, no KDE
    s = pd.read_csv(tmp_path / "samples.csv")
    assert list(s.columns) == PER_SAMPLE_COLUMNS and len(s) == 2 * scene_batch("eth", "test", WindowConfig()).size
    t = pd.read_csv(tmp_path / "metrics_by_type.csv")
    assert set(t["type"]) == {1, 2, 3, 4}


def test_neighbour_futures_by_hand():
    """Agent 1 walks along +x; agent 2 stands at (3, 1) and leaves after the second future
    frame; agent 3 appears only in the future (never a neighbour)."""
    rows = [(t, 1, 0.5 * t, 0.0) for t in range(6)]
    rows += [(t, 2, 3.0, 1.0) for t in range(5)]
    rows += [(t, 3, 9.0, 9.0) for t in range(3, 6)]
    cfg = WindowConfig(obs_len=3, pred_len=3, max_neighbours=2, protocol="single")  # agent 1 alone is fully present
    b = windows_from_frame(_table(rows), cfg)
    i = int(np.flatnonzero((b.agent_id == 1) & (b.start_frame == 0))[0])
    # agent 1's frame: origin (1, 0) at frame 2, heading +x; agent 2 at local (2, 1)
    np.testing.assert_array_equal(b.nbr_fut_mask[i, 0], [True, True, False])
    np.testing.assert_allclose(b.nbr_fut[i, 0], [[2.0, 1.0], [2.0, 1.0], [0.0, 0.0]])
    assert not b.nbr_fut_mask[i, 1].any()  # agent 3 was not seen in the observed frames
    pred = windows_from_frame(_table(rows), cfg, future=False)
    assert not pred.nbr_fut_mask.any() and not pred.nbr_fut.any()


def _univ_subsample(n=300):
    window = WindowConfig(pred_len=12)
    batch = scene_batch("univ", "test", window)
    return window, batch.take(np.arange(0, batch.size, -(-batch.size // n)))


def test_col_gt_counts_every_agent_seen_in_the_observed_frames_on_univ():
    """TrajNet++ Col-II on univ (up to 75 others a window, far more than the K = 12 nearest a
    method sees): evaluate's per-agent col_gt, deterministic and over 4 samples, equals the loop
    over the raw files, and the subsample has collisions with agents outside the K nearest."""
    window, batch = _univ_subsample(200)
    ev = evaluate(["cvm"], ["univ"], [12], progress=False, max_samples=200, per_sample=True, samples=4, seed=3)
    smp = methods.make("cvm", methods.Context(window=window, scene="univ")).predict(batch, samples=4, seed=3)
    ref = ref_col_gt(batch, smp.samples, "univ")  # [B, 4]
    np.testing.assert_array_equal(ev.per_sample["col_gt"].to_numpy(), ref.mean(axis=1))
    assert ev.table.iloc[0]["col_gt"] == pytest.approx(ref.mean())
    nbr = to_world(batch.nbr_fut.reshape(batch.size, -1, 2), batch.origin, batch.rotation).reshape(batch.nbr_fut.shape)
    nearest = np.asarray(collisions(smp.samples, nbr, batch.nbr_fut_mask))
    assert not (nearest & ~ref).any() and (ref & ~nearest).sum() >= 10  # the K nearest miss some


def test_col_gt_pairs_left_out_by_their_boxes_never_collide(monkeypatch):
    """gt_collisions tests only the (row, other) pairs whose boxes come within 0.2 m: it equals
    the test of every pair (``collisions`` against all others of the window), with wide samples
    (k = 8, noise x 3) and with pair blocks of 256 (a small budget)."""
    window, batch = _univ_subsample(300)
    others = scene_others("univ", "test", window)
    cvm = methods.make("cvm", methods.Context(window=window, scene="univ",
                                              options=(("sigma_heading", "0.45"), ("sigma_speed", "0.9"))))
    smp = cvm.predict(batch, samples=8, seed=1).samples
    win = window_of(others, batch.scene, batch.start_frame)
    mask = others.fut_mask[win] & (others.agent_id[win] != batch.agent_id[:, None])[..., None]
    every = np.asarray(collisions(smp, others.fut[win], mask))
    got = scoring.gt_collisions(smp, win, batch.agent_id, others)
    assert every.mean() > 0.1
    np.testing.assert_array_equal(got, every)
    monkeypatch.setattr(scoring, "_BUDGET", 8 * 12 * 256)
    np.testing.assert_array_equal(scoring.gt_collisions(smp, win, batch.agent_id, others), every)


def test_window_others_by_hand():
    """Agent 1 walks; 2 stands 30 m away (no cap by distance); 3 is seen only in the observed
    frames and leaves (fewer than two future frames: no segment, left out); 4 appears only in
    the future (not seen in the observed frames: not an other); 5 is seen at the first observed
    frame only, then again at two future frames."""
    rows = [(t, 1, 0.5 * t, 0.0) for t in range(6)] + [(t, 2, 30.0, 1.0) for t in range(6)]
    rows += [(t, 3, 1.0, 1.0) for t in range(4)] + [(t, 4, 9.0, 9.0) for t in range(3, 6)]
    rows += [(0, 5, 2.0, 2.0), (4, 5, 2.0, 2.5), (5, 5, 2.0, 3.0)]
    ix = track_index(_table(rows))
    o = window_others(ix, [0], 3, 3, name="hand")
    assert o.scene.tolist() == ["hand"] and o.start_frame.tolist() == [0]
    assert o.agent_id[0].tolist() == [1.0, 2.0, 5.0]
    np.testing.assert_array_equal(o.fut_mask[0], [[1, 1, 1], [1, 1, 1], [0, 1, 1]])
    np.testing.assert_allclose(o.fut[0, 2], [[0, 0], [2.0, 2.5], [2.0, 3.0]])
    np.testing.assert_allclose(o.fut[0, 0, :, 0], [1.5, 2.0, 2.5])
    with pytest.raises(Exception, match="needs 6 frames"):
        window_others(ix, [1], 3, 3)


@pytest.mark.slow
def test_col_gt_of_cvm_on_the_whole_univ_split_equals_the_loop():
    """The whole univ test split (24,334 agents): cvm's col_gt per agent equals the loop over the
    raw files (TrajNet++'s rule), about 0.20 (the K = 12 nearest gave 0.160)."""
    ev = evaluate(["cvm"], ["univ"], [12], progress=False, per_sample=True)
    window = WindowConfig(pred_len=12)
    batch = scene_batch("univ", "test", window)
    pred = methods.make("cvm", methods.Context(window=window, scene="univ"))(batch)
    ref = ref_col_gt(batch, pred[:, None], "univ")[:, 0]
    np.testing.assert_array_equal(ev.per_sample["col_gt"].to_numpy(), ref)
    assert 0.19 < ref.mean() < 0.21
