"""Weight tuning: soft -> hard on real queries, FD gradients, reparametrisation, one step
down, leave-one-out candidates, no test-split reads, params JSON round trip, CLI wiring."""
from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from click.testing import CliRunner

from pfmap_jax import path as sp
from pfmap_jax import tune as T
from pfmap_jax.data import database as dbmod
from pfmap_jax.data import readers as iomod
from pfmap_jax.data import windows as winmod
from pfmap_jax.tune import batches as tune_batches
from pfmap_jax.models.pfmap import ModelConfig, maps_chunk, params_from_json
from pfmap_jax.params import MapParams, default_params

CFG = ModelConfig()
SCENE = "univ"  # the smallest training split
BS = 8  # minibatch of the one-step test and of the fit test (they share one compiled step)


@pytest.fixture(scope="module")
def data():
    return T.prepare(SCENE, CFG, n_train=32, n_val=16, exclude="structure", seed=0)


def _leaves_close(a, b, **kw):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), **kw)


# ----------------------------------------------------------------------- reparametrisation


def test_round_trip_and_constraints():
    paper = default_params()
    _leaves_close(T.constrain(T.unconstrain(paper)), paper, rtol=1e-5)
    rng = np.random.default_rng(0)
    raw = T.RawParams(*(jnp.asarray(rng.normal(0, 3, np.shape(x)), jnp.float32) for x in T.unconstrain(paper)))
    p = T.constrain(raw)
    assert isinstance(p, MapParams)
    for name in ("cand_w", "nbr_scale", "dest_w", "mu", "nu", "cost_scale"):
        assert np.all(np.asarray(getattr(p, name)) > 0), name
    assert float(p.eta) < 0
    assert 0 < float(p.nbr_decay) < 1
    _leaves_close(T.unconstrain(p), raw, rtol=1e-4, atol=1e-4)
    # the paper's values sit at the documented raw points
    r = T.unconstrain(paper)
    assert float(r.w0) == pytest.approx(1.0)
    assert float(r.cost_scale) == pytest.approx(0.0, abs=1e-7)
    assert float(r.eta) == pytest.approx(np.log(10.0), rel=1e-6)


# ----------------------------------------------------------------------- relaxation


@pytest.mark.slow  # dataset-wide or a second route to a default check; kept for -m slow (suite time)
def test_soft_approaches_hard_on_real_queries(data):
    train, _ = data
    d = train.take(np.arange(16))
    params = default_params()
    hard, fm = maps_chunk(params, CFG, d.q, d.cand, d.cand_mask)  # predict_chunk + the maps
    assert bool(np.all(hard.reached))
    soft = jax.jit(jax.vmap(lambda q, c, m, tau: T.predict_one_soft(params, CFG, q, c, m, tau),
                            in_axes=(0, 0, 0, None)))
    # the hard cost-to-go at the start cell (unique even where shortest paths tie)
    cost = jax.vmap(lambda w, ok: sp.cell_cost(w, ok, params.cost_scale))(fm.weights, fm.passable)
    dist = jax.vmap(lambda c, t: sp.distance_to_target(c, t)[0])(cost, fm.target_ij)
    si, sj, _ = CFG.map.grid.cell_of(d.q.obs[:, -1])
    hard_value = np.asarray(dist[jnp.arange(16), si, sj])
    errs, verrs = [], []
    for tau in (0.3, 1e-2, 1e-5):
        s = soft(d.q, d.cand, d.cand_mask, tau)
        e = np.abs(np.asarray(s.traj) - np.asarray(hard.traj)).max(axis=(1, 2))  # [16]
        errs.append(e)
        verrs.append(np.abs(np.asarray(s.value) - hard_value).max())
        assert np.isfinite(np.asarray(s.traj)).all()
    means = [e.mean() for e in errs]
    assert means[0] > means[1] > means[2], means
    assert means[0] > 0.05, "tau = 0.3 should be visibly soft"
    # ties between equal-cost 8-connected paths: the soft walk averages them, the greedy
    # hard path picks one; most queries have none, none differs by more than a cell diagonal
    assert (errs[2] < 1e-3).sum() >= 12, errs[2]
    assert errs[2].max() < 0.2 * np.sqrt(2) + 1e-3
    assert verrs[0] > verrs[1] > verrs[2] and verrs[2] < 1e-3, verrs


def test_gradients_match_finite_differences(data):
    train, _ = data
    with jax.enable_x64(True):
        d = jax.tree.map(
            lambda a: jnp.asarray(np.asarray(a), jnp.float64) if np.issubdtype(np.asarray(a).dtype, np.floating)
            else jnp.asarray(a), train.take(np.arange(4)))
        raw = T.unconstrain(default_params(jnp.float64))
        # one compiled program (value and gradient): a separately jitted loss would be a
        # second compilation as large; the finite differences use its value
        value_and_grad = jax.jit(jax.value_and_grad(T.make_loss(CFG, 0.05, fde_weight=0.5)))
        loss = lambda r, b: value_and_grad(r, b)[0]  # noqa: E731
        value, grad = value_and_grad(raw, d)
        assert np.isfinite(float(value))
        for name, i in (("w0", ()), ("cand_w", 0), ("dest_w", 0), ("dest_w", 5), ("cost_scale", ())):
            assert abs(float(np.asarray(getattr(grad, name))[i])) > 1e-7, (name, i)
        rng = np.random.default_rng(1)
        eps = 1e-5
        for _ in range(3):
            v = jax.tree.map(lambda x: jnp.asarray(rng.normal(size=np.shape(x))), raw)
            plus = jax.tree.map(lambda x, y: x + eps * y, raw, v)
            minus = jax.tree.map(lambda x, y: x - eps * y, raw, v)
            fd = (float(loss(plus, d)) - float(loss(minus, d))) / (2 * eps)
            ad = sum(float(jnp.vdot(g, y)) for g, y in zip(jax.tree.leaves(grad), jax.tree.leaves(v)))
            assert ad == pytest.approx(fd, rel=1e-4, abs=1e-8)


def _fit_step(opt):
    """``make_step`` called exactly as ``fit`` calls it with the default ``TuneConfig`` (the
    memo is keyed on the call's arguments as written): the fit test below reuses this step's
    compilation."""
    tc = T.TuneConfig()
    return T.make_step(CFG, opt, float(tc.tau), fde_weight=float(tc.fde_weight), n_iter=tc.n_iter,
                       n_steps=tc.n_iter, frozen=tuple(tc.frozen))


def test_one_step_decreases_loss(data):
    train, _ = data
    mb = train.take(np.arange(BS))
    opt = T.make_optimizer(0.05)
    step = _fit_step(opt)
    assert _fit_step(opt) is step  # memoised: one compile per setting
    raw0 = T.unconstrain(default_params())
    raw1, state1, loss0 = step(raw0, opt.init(raw0), mb)
    _, _, loss1 = step(raw1, state1, mb)  # the loss at raw1
    assert step._cache_size() == 1  # both steps ran one compiled function (no recompilation)
    assert np.isfinite(float(loss0))
    assert float(loss1) < float(loss0) - 1e-4, (float(loss0), float(loss1))
    moved = [float(jnp.max(jnp.abs(a - b))) for a, b in zip(raw1, raw0)]
    assert max(moved) == pytest.approx(0.05, rel=1e-3)  # Adam's first step: lr per leaf
    with pytest.raises(ValueError, match="unknown leaves"):
        T.make_step(CFG, opt, T.DEFAULT_TAU, frozen=("nope",))


# ----------------------------------------------------------------------- data


@pytest.mark.slow  # dataset-wide or a second route to a default check; kept for -m slow (suite time)
def test_leave_one_out_candidates():
    from pfmap_jax.data.windows import WindowConfig
    from pfmap_jax.matching.candidates import candidates, matcher_for

    full = dbmod.build_database(SCENE, WindowConfig(pred_len=12))
    names, counts = np.unique(full.scene, return_counts=True)
    stems = names[counts >= 150][:3]  # equal parts: every leave-one-file-out database has one shape
    rows = np.concatenate([np.flatnonzero(full.scene == s)[:150] for s in stems])
    db = full.take(rows)
    train = winmod.scene_batch(SCENE, "train", WindowConfig(pred_len=12))
    # queries: 4 structures of each stem (the database holds them)
    key = {(s, f, a): i for i, (s, f, a) in enumerate(zip(train.scene, train.start_frame, train.agent_id))}
    qi = [key[(db.scene[i], db.start_frame[i], db.agent_id[i])] for s in stems
          for i in np.flatnonzero(db.scene == s)[[0, 20, 40, 60]]]
    q = train.take(np.array(qi))
    # without leave-one-out the best match is the query itself (so the checks below can fail)
    naive, _, res, _ = candidates(q, db, matcher_for(db), 3)
    assert np.allclose(naive[:, 0], q.fut, atol=1e-6) and np.allclose(res[:, 0], 0, atol=1e-3)

    cand, mask, idx = T.loo_candidates(q, db, 3, exclude="structure")
    assert mask.all()
    np.testing.assert_array_equal(cand, db.fut[idx])
    own = (db.scene[idx] == q.scene[:, None]) & (db.start_frame[idx] == q.start_frame[:, None]) & (
        db.agent_id[idx] == q.agent_id[:, None])
    assert not own.any()
    assert (db.scene[idx] == q.scene[:, None]).any(), "structure rule keeps same-file matches"
    cand, mask, idx = T.loo_candidates(q, db, 3, exclude="file")
    assert mask.all()
    np.testing.assert_array_equal(cand, db.fut[idx])
    assert not (db.scene[idx] == q.scene[:, None]).any()
    with pytest.raises(ValueError):
        T.loo_candidates(q, db, 3, exclude="agent")


# ----------------------------------------------------------------------- fit


@pytest.fixture(scope="module")
def fitted():
    """A tiny fit with every route to the test split booby-trapped."""
    test_files = {str(p) for p in iomod.split_files(SCENE, "test")}
    reads = []
    real_split, real_batch, real_read = iomod.split_files, winmod.scene_batch, winmod.read_trajectories

    def split(scene, part):
        if part == "test":
            raise AssertionError(f"fit asked for the test split of {scene}")
        return real_split(scene, part)

    def batch(scene, part, window):
        if part == "test":
            raise AssertionError(f"fit loaded the test split of {scene}")
        return real_batch(scene, part, window)

    def read(path, *a, **kw):
        reads.append(str(path))
        return real_read(path, *a, **kw)

    # the per-file and per-split caches between the fit and the reader: emptied, so that every
    # file the fit uses is read again, through the recorder (whatever ran before in this process)
    for cached in (dbmod._windows, dbmod._build, winmod.scene_batch, winmod.scene_others):
        cached.cache_clear()
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(iomod, "split_files", split)
        mp.setattr(dbmod, "split_files", split)
        mp.setattr(winmod, "split_files", split)
        mp.setattr(winmod, "scene_batch", batch)
        mp.setattr(tune_batches, "split_files", split)
        mp.setattr(tune_batches, "scene_batch", batch)
        mp.setattr(winmod, "read_trajectories", read)
        tcfg = T.TuneConfig(batch_size=BS, n_train=16, n_val=16, eval_every=1, patience=None,
                            exclude="structure")
        result = T.fit(SCENE, 12, steps=2, tcfg=tcfg, progress=False)
    assert not test_files & set(reads)
    # the recorder saw the fit's reads: every training and validation file of the scene, read
    # from disk (the caches above the reader were emptied first), and nothing else
    assert set(reads) == {str(p) for part in ("train", "val") for p in real_split(SCENE, part)}, sorted(reads)
    return result


def test_fit_never_reads_test_and_keeps_best(fitted):
    assert [h["step"] for h in fitted.history] == [0, 1, 2]
    assert all("val_ade" in h for h in fitted.history)
    best = min(fitted.history, key=lambda h: h["val_ade"])
    assert fitted.best_step == best["step"]
    assert fitted.val_ade == pytest.approx(best["val_ade"])
    assert fitted.val_ade <= fitted.paper_val_ade == pytest.approx(fitted.history[0]["val_ade"])
    assert fitted.meta["n_train"] == 16 and fitted.meta["scene"] == SCENE
    if fitted.best_step == 0:  # the paper's weights come back bit for bit
        for a, b in zip(fitted.params, default_params()):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    else:
        assert not np.allclose(np.asarray(fitted.params.dest_w), np.asarray(default_params().dest_w))


def test_params_json_round_trip(fitted, tmp_path):
    from pfmap_jax.data.windows import WindowConfig
    from pfmap_jax.harness.fit_report import write_fit
    from pfmap_jax.methods import Context
    from pfmap_jax.methods.pfmap import model_from_context

    # a fit that moved the weights: step 1 of the history is not the paper
    out, png = write_fit(fitted, tmp_path / "p.json")
    assert png.is_file() and png.stat().st_size > 1000
    meta = json.loads(out.read_text())["meta"]
    for key in ("scene", "horizon", "steps", "best_step", "val_ade", "val_fde", "seconds"):
        assert key in meta
    _leaves_close(params_from_json(out), fitted.params, rtol=1e-6)
    moved = T.constrain(T.RawParams(*(r + 0.3 for r in T.unconstrain(default_params()))))
    fitted2 = T.FitResult(**{**fitted.__dict__, "params": moved, "raw": T.unconstrain(moved)})
    out2, _ = write_fit(fitted2, tmp_path / "q.json")
    model = model_from_context(Context(window=WindowConfig(pred_len=12), scene=SCENE, params=str(out2)))
    _leaves_close(model.params, moved, rtol=1e-6)
    assert not np.allclose(np.asarray(model.params.cand_w), np.asarray(default_params().cand_w))


def test_cli_tune_wiring(fitted, tmp_path, monkeypatch):
    from pfmap_jax.cli import cli

    calls = []

    def fake_fit(scene, horizon, tcfg, progress):
        calls.append((scene, horizon, tcfg))
        return fitted

    monkeypatch.setattr(T, "fit", fake_fit)
    out = tmp_path / "tuned.json"
    r = CliRunner().invoke(cli, ["tune", "--scene", "pooled", "--horizon", "8", "--steps", "7", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert calls[0][0] == T.POOLED and calls[0][1] == 8 and calls[0][2].steps == 7
    assert (tmp_path / "tuned_loss.png").is_file()
    _leaves_close(params_from_json(out), fitted.params, rtol=1e-6)
    r = CliRunner().invoke(cli, ["tune", "--scene", "nowhere"])
    assert r.exit_code != 0
