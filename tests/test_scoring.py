"""Scoring of predictions and samples (harness.scoring, harness.evaluate --samples): chunks of
whole windows, collisions through evaluate against an independent loop reference, best-of-k
and the KDE against direct computations, the per-sample and per-type outputs, the CLI's
bad values, and the neighbours' futures of the windows by hand."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pfmap_jax import methods
from pfmap_jax.cli import main
from pfmap_jax.data.windows import WindowConfig, scene_batch, windows_from_frame
from pfmap_jax.harness import scoring
from pfmap_jax.harness.distribution import kde_nll
from pfmap_jax.harness.evaluate import PER_SAMPLE_COLUMNS, evaluate, world_future
from pfmap_jax.types import to_world
from test_distribution import ref_collision
from test_windows import _table


def _rows(path, mask=None):
    return [(t, float(x), float(y)) for t, (x, y) in enumerate(path) if mask is None or mask[t]]


def ref_rates(batch, pred):
    """Col-II and Col-I per agent [B] by loops over agents, neighbours and window mates
    (ref_collision is test_distribution's independent TrajNet++ collision())."""
    nbr = to_world(batch.nbr_fut.reshape(batch.size, -1, 2), batch.origin, batch.rotation).reshape(batch.nbr_fut.shape)
    gt, mate = np.zeros(batch.size), np.zeros(batch.size)
    for i in range(batch.size):
        gt[i] = any(ref_collision(_rows(pred[i]), _rows(nbr[i, n], batch.nbr_fut_mask[i, n]))
                    for n in range(nbr.shape[1]))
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
    one = scoring.score_rows(batch, smp.world, smp.samples, k=4, s=6, types=True)
    monkeypatch.setattr(scoring, "_BUDGET", 4 * 16 * 12 * 7)  # chunks of about 7 rows
    many = scoring.score_rows(batch, smp.world, smp.samples, k=4, s=6, types=True)
    for a, b in zip(one, many):  # float32 KDE sums of other chunk shapes round differently (measured 1.03e-6)
        np.testing.assert_allclose(a, b, rtol=1e-5)



def test_kept_chunk_inputs_equal_streamed_ones_and_are_shared_by_methods(monkeypatch):
    window = WindowConfig(pred_len=12)
    batch = scene_batch("eth", "test", window)
    ctx = methods.Context(window=window, scene="eth")
    preds = {n: methods.make(n, ctx)(batch) for n in ("cvm", "linear")}
    scoring._CHUNKS.clear()
    kept = {n: scoring.score_rows(batch, w, w[:, None], k=1, s=1) for n, w in preds.items()}
    assert len(scoring._CHUNKS) == 1  # one batch, its chunks made once for both methods
    monkeypatch.setattr(scoring, "_KEEP", 0)  # stream every chunk, as for a large batch
    scoring._CHUNKS.clear()
    for n, w in preds.items():
        streamed = scoring.score_rows(batch, w, w[:, None], k=1, s=1)
        for a, b in zip(kept[n], streamed):
            np.testing.assert_array_equal(a, b)
    assert not scoring._CHUNKS
    assert kept["cvm"].col_gt.mean() != kept["linear"].col_gt.mean()

def test_deterministic_collisions_through_evaluate_equal_a_direct_computation():
    ev = evaluate(["cvm", "linear"], ["eth"], [12], progress=False, per_sample=True, by_type=True)
    window = WindowConfig(pred_len=12)
    batch = scene_batch("eth", "test", window)
    exercised = []
    for name in ("cvm", "linear"):
        pred = methods.make(name, methods.Context(window=window, scene="eth"))(batch)
        gt, mate = ref_rates(batch, pred)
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
