"""The samplers of issue 12 (methods.base, methods.noisy_cv, methods.noisy_steps, methods.sim,
model + path.sample):
shapes, no NaN, reproducible from the seed and independent of the batch a row is in, the
noise they claim, the deterministic prediction untouched, and the calibrated tables equal
to what experiments/calibrate_samplers.py chose on the validation splits."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from pfmap_jax import memo, methods
from pfmap_jax.data.windows import WindowConfig, scene_batch
from pfmap_jax.errors import DataError
from pfmap_jax.methods.base import check_count, row_ids, row_keys
from pfmap_jax.methods.noisy_cv import CVM_NOISE, noisy_constant_velocity
from pfmap_jax.methods.noisy_steps import STEP_NOISE, noisy_steps, step_noise, step_sampler
from pfmap_jax.methods.pfmap import MAP_SAMPLER, model_from_context
from pfmap_jax.methods.sim import top_modes
from pfmap_jax.path.cost import cell_cost
from pfmap_jax.path.relax import distance_to_target
from pfmap_jax.path.sample import boltzmann_walk, reversed_cells
from pfmap_jax.path.walk import cell_path, resample_at, resample_polyline
from pfmap_jax.types import Batch

CALIBRATION = Path(__file__).resolve().parents[2] / "results" / "calibration.csv"
SAMPLING = ["cvm", "pfmap", "simk"]  # the methods with a sampler (pfmap_plus, kinematic: deterministic so far)


def _hotel(n=12):
    window = WindowConfig(pred_len=8)  # the leakage and golden tests' database (shared cache)
    batch = scene_batch("hotel", "test", window)
    return window, batch.take(np.arange(0, batch.size, batch.size // n)[:n])


def _fresh(batch):
    """A copy of ``batch`` sharing no array with it."""
    return Batch(*(np.array(a, copy=True) for a in batch))


# as many samples as tests/methods/test_leakage.py draws: with the shipped chunk, pfmap's compiled
# predict_chunk and sample_chunk are the ones the leakage (and golden) tests compiled
K = 5


@pytest.fixture(scope="module")
def made():
    """Each method built once for the module (its database and its compiled chunks shared;
    the shipped chunk, padded, so that the compilations of test_golden / test_leakage serve)."""
    window, _ = _hotel()
    cache = {}

    def get(name, options=()):
        if (name, options) not in cache:
            cache[name, options] = methods.make(name, methods.Context(window=window, scene="hotel", options=options))
        return cache[name, options]

    return get


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n == "pfmap" else n for n in SAMPLING])
def test_samples_shapes_seed_and_batch_independence(name, made):
    window, batch = _hotel()
    pr = made(name)
    assert pr.can_sample and pr.sampler_note
    fc = pr.predict(batch, samples=K, seed=4)
    assert fc.samples.shape == (batch.size, K, 8, 2) and np.isfinite(fc.samples).all()
    np.testing.assert_array_equal(fc.world, pr(batch))  # the single prediction is untouched
    # reproducible: a second predictor, made on its own, on a fresh copy of the batch (no cache
    # keyed by the arrays can serve it the first run's values), draws the same samples
    memo.clear_all()
    again = methods.make(name, methods.Context(window=window, scene="hotel"))
    np.testing.assert_array_equal(again.predict(_fresh(batch), samples=K, seed=4).samples, fc.samples)
    # a row draws the same samples in another batch (row keys from scene, frame and agent)
    idx = np.array([5, 0, 7])
    np.testing.assert_allclose(pr.sample(batch.take(idx), K, seed=4), fc.samples[idx], atol=1e-5)
    other = pr.sample(batch, K, seed=5)
    if name == "simk":  # its modes are the matches: the seed is not used
        np.testing.assert_array_equal(other, fc.samples)
    else:
        assert not np.allclose(other, fc.samples)
        assert np.ptp(fc.samples, axis=1).max() > 0.05  # the samples differ from each other


@pytest.mark.parametrize("name", ["linear", "sim1"])
def test_deterministic_methods_refuse_samples_in_one_line(name, made):
    window, batch = _hotel(4)
    pr = made(name)
    assert not pr.can_sample
    with pytest.raises(DataError) as err:
        pr.predict(batch, samples=3)
    assert "\n" not in str(err.value) and "deterministic" in str(err.value)


def test_zero_noise_samples_are_the_constant_velocity_prediction(made):
    window, batch = _hotel()
    for noise in ("constant", "walk"):
        opts = (("noise", noise), ("sigma_heading", "0"), ("sigma_speed", "0"))
        pr = made("cvm", opts)
        fc = pr.predict(batch, samples=3, seed=0)
        np.testing.assert_allclose(fc.samples, np.repeat(fc.world[:, None], 3, axis=1), atol=1e-4)


def test_noisy_cv_has_the_noise_it_claims():
    """Constant: one heading and log-speed offset per sample, std sigma; walk: the offsets
    of step t have std sigma * sqrt(t)."""
    n, k, p, sh, ss = 4000, 4, 6, 0.2, 0.3
    obs = jnp.tile(jnp.array([[[-0.5, 0.0], [0.0, 0.0]]]), (n, 1, 1))  # speed 0.5 along +x
    keys = jax.vmap(jax.random.fold_in, in_axes=(None, 0))(jax.random.key(0), jnp.arange(n))
    for walk in (False, True):
        s = np.asarray(noisy_constant_velocity(obs, keys, jnp.float32(sh), jnp.float32(ss), k=k, p=p, walk=walk))
        steps = np.diff(np.concatenate([np.zeros((n, k, 1, 2)), s], axis=2), axis=2)  # [n, k, p, 2]
        heading = np.arctan2(steps[..., 1], steps[..., 0]).reshape(-1, p)
        logspeed = np.log(np.linalg.norm(steps, axis=-1) / 0.5).reshape(-1, p)
        scale = np.sqrt(np.arange(1, p + 1)) if walk else np.ones(p)
        np.testing.assert_allclose(heading.std(axis=0), sh * scale, rtol=0.06)
        np.testing.assert_allclose(logspeed.std(axis=0), ss * scale, rtol=0.06)
        np.testing.assert_allclose(heading.mean(axis=0), 0.0, atol=0.03 * scale.max())
        if not walk:  # held over the horizon
            np.testing.assert_allclose(heading, np.broadcast_to(heading[:, :1], heading.shape), atol=1e-5)


def test_simk_samples_are_its_top_matches_best_first(made):
    window, batch = _hotel()
    simk = made("simk", (("match", "exact"),))
    modes = simk.sample(batch, 5)
    best = made("sim1", (("match", "exact"),))(batch)
    np.testing.assert_array_equal(modes[:, 0], simk(batch))  # sample 0 is the prediction itself
    np.testing.assert_allclose(modes[:, 1], best, atol=1e-9)  # the first draw is Sim-1's match


def test_sim1_and_simk_share_one_match_and_sim1_is_the_best_match(made, monkeypatch):
    from pfmap_jax.data.database import build_database
    from pfmap_jax.matching import candidates as cmod
    from pfmap_jax.matching.index import match
    from pfmap_jax.types import to_world

    window, batch = _hotel()
    batch = batch.take(np.arange(batch.size))  # arrays of its own: no other test's match is reused
    runs = []
    monkeypatch.setattr(cmod, "match", lambda *a, **kw: runs.append(a[2:]) or match(*a, **kw))
    one = made("sim1")(batch)
    made("simk")(batch)
    assert len(runs) == 1  # simk read sim1's match
    db = build_database("hotel", window)
    fut, ok, _, _ = cmod.candidates(batch, db, cmod.matcher_for(db), 1)  # a k = 1 match of its own
    assert len(runs) == 2 and ok.all()
    np.testing.assert_array_equal(one, to_world(fut[:, 0], batch.origin, batch.rotation))


def test_top_modes_repeat_the_valid_matches_in_order():
    fut = np.arange(4, dtype=float)[None, :, None, None] * np.ones((2, 4, 3, 2))
    mask = np.array([[True, False, True, False], [False, False, False, False]])
    out = top_modes(fut, mask)
    np.testing.assert_array_equal(out[0, :, 0, 0], [0, 2, 0, 2])
    np.testing.assert_array_equal(out[1], 0.0)  # no match: stands still like its mean


def test_row_ids_and_counts():
    _, batch = _hotel()
    ids = row_ids(batch)
    assert ids.dtype == np.uint32 and len(set(ids.tolist())) == batch.size
    np.testing.assert_array_equal(row_ids(batch.take([3, 1])), ids[[3, 1]])
    assert jax.random.key_data(row_keys(batch, 7)).shape == (batch.size, 2)
    for bad in (0, -1, "2.5", "2.0", "abc", True, 2.0, None):
        with pytest.raises(DataError) as err:
            check_count(bad, "--samples")
        assert "\n" not in str(err.value)
    assert check_count("20", "--samples") == 20 and check_count(np.int64(3), "k") == 3


# --------------------------------------------------------------------------- noisy_steps


def _curve(obs):
    """A toy deterministic model: p = 8 steps that turn by 0.2 rad each and grow in length,
    from the last observed position along the last observed displacement. obs [B, f, 2] -> [B, 8, 2]."""
    v = obs[:, -1] - obs[:, -2]
    head = np.arctan2(v[:, 1], v[:, 0])[:, None] + 0.2 * np.arange(1, 9)  # [B, 8]
    length = (np.linalg.norm(v, axis=-1)[:, None] + 0.05) * (1 + 0.1 * np.arange(8))
    steps = np.stack([length * np.cos(head), length * np.sin(head)], axis=-1)
    return obs[:, -1:] + np.cumsum(steps, axis=1)


def _toy_predictor(noise):
    local = lambda batch: (_curve(batch.obs), "diag")  # noqa: E731
    return methods.Predictor(local, step_sampler(local, noise), "toy")


def test_step_sampler_with_zero_noise_is_the_prediction():
    window, batch = _hotel()
    for variant in ("constant", "walk"):
        pr = _toy_predictor((variant, 0.0, 0.0))
        fc = pr.predict(batch, samples=4, seed=3)
        np.testing.assert_array_equal(fc.world, pr(batch))  # the prediction untouched
        np.testing.assert_allclose(fc.samples, np.repeat(fc.world[:, None], 4, axis=1), atol=1e-4)
        traj, diag, smp = step_sampler(lambda b: (_curve(b.obs), "diag"), (variant, 0.0, 0.0))(
            batch, 4, row_keys(batch, 0))  # the shapes of the predict call above: no new compilation
        assert diag == "diag" and smp.shape == (batch.size, 4, 8, 2)


def test_step_sampler_has_the_noise_it_claims():
    """Relative to the model's own step t: heading offsets of std sigma (constant: the same at
    every step) or sigma * sqrt(t) (walk), log-length offsets likewise, centred on 0."""
    n, k, sh, ss = 3000, 4, 0.15, 0.25
    obs = np.tile(np.array([[[-0.4, 0.1], [0.0, 0.0]]]), (n, 1, 1))
    mean = _curve(obs)  # [n, 8, 2]
    p = mean.shape[1]
    mstep = np.diff(np.concatenate([obs[:, -1:], mean], axis=1), axis=1)  # [n, p, 2]
    keys = jax.vmap(jax.random.fold_in, in_axes=(None, 0))(jax.random.key(1), jnp.arange(n))
    for walk in (False, True):
        s = np.asarray(noisy_steps(jnp.asarray(mean, jnp.float32), jnp.asarray(obs[:, -1], jnp.float32), keys,
                                   jnp.float32(sh), jnp.float32(ss), k=k, walk=walk))
        steps = np.diff(np.concatenate([np.broadcast_to(obs[:, None, -1:], (n, k, 1, 2)), s], axis=2), axis=2)
        dh = np.angle(np.exp(1j * (np.arctan2(steps[..., 1], steps[..., 0])
                                   - np.arctan2(mstep[:, None, :, 1], mstep[:, None, :, 0])))).reshape(-1, p)
        dl = np.log(np.linalg.norm(steps, axis=-1) / np.linalg.norm(mstep, axis=-1)[:, None]).reshape(-1, p)
        scale = np.sqrt(np.arange(1, p + 1)) if walk else np.ones(p)
        np.testing.assert_allclose(dh.std(axis=0), sh * scale, rtol=0.06)
        np.testing.assert_allclose(dl.std(axis=0), ss * scale, rtol=0.06)
        np.testing.assert_allclose(dh.mean(axis=0), 0.0, atol=0.02 * scale.max())
        np.testing.assert_allclose(dl.mean(axis=0), 0.0, atol=0.02 * scale.max())
        if not walk:
            np.testing.assert_allclose(dh, np.broadcast_to(dh[:, :1], dh.shape), atol=1e-4)


@pytest.mark.slow  # dataset-wide or a second route to a default check; kept for -m slow (suite time)
def test_step_sampler_around_a_constant_velocity_mean_is_noisy_cv():
    """The noisy-CV rule applied to the mean steps: with cvm's prediction as the mean, the
    samples are noisy_cv's (same keys, same normals)."""
    window, batch = _hotel()
    obs = jnp.asarray(batch.obs, jnp.float32)
    v = batch.obs[:, -1] - batch.obs[:, -2]
    mean = batch.obs[:, -1:] + v[:, None] * np.arange(1, 9)[None, :, None]
    keys = row_keys(batch, 2)
    for walk in (False, True):
        want = noisy_constant_velocity(obs, keys, jnp.float32(0.2), jnp.float32(0.3), k=5, p=8, walk=walk)
        got = noisy_steps(jnp.asarray(mean, jnp.float32), obs[:, -1], keys, jnp.float32(0.2), jnp.float32(0.3),
                          k=5, walk=walk)
        np.testing.assert_allclose(got, want, atol=1e-4)


def test_step_sampler_seed_batch_independence_and_standing_agents():
    window, batch = _hotel()
    pr = _toy_predictor(("walk", 0.2, 0.3))
    # 4 samples of the dozen rows: the shapes of the zero-noise test (one compilation of noisy_steps)
    fc = pr.predict(batch, samples=4, seed=4)
    assert np.isfinite(fc.samples).all() and np.ptp(fc.samples, axis=1).max() > 0.05
    np.testing.assert_array_equal(pr.sample(batch, 4, seed=4), fc.samples)
    idx = np.array([7, 2, 0])
    np.testing.assert_allclose(pr.sample(batch.take(idx), 4, seed=4), fc.samples[idx], atol=1e-5)
    assert not np.allclose(pr.sample(batch, 4, seed=5), fc.samples)
    # a model that stops the agent: every sample stands, no NaN (the KDE adds its jitter)
    stand = lambda b: (np.repeat(b.obs[:, -1:], 8, axis=1), None)  # noqa: E731
    _, _, smp = step_sampler(stand, ("walk", 0.3, 0.3))(batch, 4, row_keys(batch, 0))
    np.testing.assert_allclose(smp, np.repeat(np.repeat(batch.obs[:, None, -1:], 4, 1), 8, 2), atol=1e-6)
    for bad in (("walk", -0.1, 0.2), ("walk", 0.1, float("inf")), ("drift", 0.1, 0.1)):
        with pytest.raises(DataError) as err:
            step_sampler(stand, bad)
        assert "\n" not in str(err.value)


def test_step_noise_reads_its_table_and_the_options():
    assert step_noise("pfmap_plus", "hotel", {}) == STEP_NOISE["pfmap_plus"]["hotel"]
    assert step_noise("pfmap_plus", "hotel", {"noise": "constant", "sigma_speed": "0.5"})[::2] == ("constant", 0.5)
    assert step_noise("pfmap_plus", "nowhere", {}) == STEP_NOISE["pfmap_plus"][None]
    with pytest.raises(DataError):
        step_noise("pfmap_plus", "hotel", {"sigma_heading": "-1"})


# --------------------------------------------------------------------------- path.sample


def _random_cost(seed, h=12, w=9, blocked=0.15):
    rng = np.random.default_rng(seed)
    weights = rng.normal(0, 20, (h, w)).astype(np.float32)
    passable = rng.random((h, w)) > blocked
    passable[0, 4] = passable[h - 1, 2] = True
    return cell_cost(jnp.asarray(weights), jnp.asarray(passable), 1.0)


def test_boltzmann_walk_is_the_greedy_descent_at_low_temperature():
    for seed in range(6):
        cost = _random_cost(seed)
        target = jnp.array([0, 4])
        dist, _ = distance_to_target(cost, target)
        start = jnp.array([11, 2])
        cells, length, reached = (x[0] for x in cell_path(dist[None], cost[None], start[None], target[None]))
        wc, wl, wr = boltzmann_walk(dist, cost, start, target, jax.random.key(seed), 1e-7, n_steps=200)
        assert bool(wr) == bool(reached)
        if bool(reached):
            assert int(wl) == int(length)
            np.testing.assert_array_equal(np.asarray(wc)[: int(wl)], np.asarray(cells)[: int(length)])


def test_boltzmann_walks_are_valid_paths_and_vary_with_temperature():
    """tau is in cost units: here the whole descent from the start costs dist[start] ~ 0.9
    (0.2 m cells), so tau = 0.05 is a few percent of it (the calibrated range) while a tau
    of the order of dist[start] is close to an unguided random walk."""
    cost = _random_cost(1, blocked=0.0)
    target, start = jnp.array([0, 4]), jnp.array([11, 2])
    dist, _ = distance_to_target(cost, target)
    walk = jax.vmap(lambda key, tau: boltzmann_walk(dist, cost, start, target, key, tau, n_steps=200),
                    in_axes=(0, None))
    keys = jax.random.split(jax.random.key(0), 40)
    stats = {}
    for tau in (1e-4, 0.05, 0.5):
        cells, lengths, reached = (np.asarray(x) for x in walk(keys, tau))
        paths = set()
        for c, n, r in zip(cells, lengths, reached):
            n = int(n)
            if tau < 0.5:  # at low temperature every walk arrives
                assert bool(r)
            if bool(r):
                assert (c[n - 1] == [0, 4]).all()
            assert (c[0] == [11, 2]).all()
            assert (np.abs(np.diff(c[:n], axis=0)).max(axis=1) == 1).all()  # 8-neighbour steps
            assert (c[n:] == c[n - 1]).all()
            paths.add(tuple(map(tuple, c[:n])))
        stats[tau] = len(paths), float(np.mean(lengths))
    assert stats[1e-4][0] == 1  # the greedy descent
    assert stats[0.05][0] > 3  # near-optimal alternatives
    assert stats[1e-4][1] <= stats[0.05][1] < stats[0.5][1]  # hotter walks wander longer
    # reproducible from the key
    a = boltzmann_walk(dist, cost, start, target, jax.random.key(3), 0.05, n_steps=200)
    b = boltzmann_walk(dist, cost, start, target, jax.random.key(3), 0.05, n_steps=200)
    np.testing.assert_array_equal(a[0], b[0])


def test_boltzmann_walk_from_a_blocked_cell_is_the_cell_alone():
    cost = _random_cost(2).at[11, 2].set(jnp.inf)
    dist, _ = distance_to_target(cost, jnp.array([0, 4]))
    c, n, r = boltzmann_walk(dist, cost, jnp.array([11, 2]), jnp.array([0, 4]), jax.random.key(0), 0.1)
    assert not bool(r) and int(n) == 1 and (np.asarray(c) == [11, 2]).all()


def test_reversed_cells_and_resample_at():
    cells = jnp.array([[0, 0], [1, 1], [2, 1], [2, 1], [2, 1]])
    np.testing.assert_array_equal(reversed_cells(cells, 3), [[2, 1], [1, 1], [0, 0], [0, 0], [0, 0]])
    rng = np.random.default_rng(0)
    verts = jnp.asarray(np.concatenate([rng.normal(size=(6, 2)), np.repeat(rng.normal(size=(1, 2)), 3, 0)]),
                        jnp.float32)
    p = 7
    np.testing.assert_allclose(resample_at(verts, jnp.arange(1, p + 1) / p), resample_polyline(verts, p), atol=1e-6)
    half = resample_at(jnp.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]]), jnp.array([0.25, 0.5, 1.0]))
    np.testing.assert_allclose(half, [[1.0, 0.0], [2.0, 0.0], [2.0, 2.0]], atol=1e-6)


# --------------------------------------------------------------------------- calibration


def test_code_tables_are_what_the_calibration_chose():
    """CVM_NOISE, MAP_SAMPLER and STEP_NOISE hold the validation-NLL minimum of
    results/calibration.csv for every scene and for all validation files (None)."""
    df = pd.read_csv(CALIBRATION)
    best = df.loc[df.groupby(["method", "scene"])["nll"].idxmin()]
    tables = [("cvm", CVM_NOISE, False), *((m, t, True) for m, t in MAP_SAMPLER.items()),
              *((m, t, False) for m, t in STEP_NOISE.items())]
    for method, table, has_tau in tables:
        got = best[best.method == method]
        assert set(got.scene) == {"eth", "hotel", "univ", "zara1", "zara2", "all"}, method
        assert set(table) == {"eth", "hotel", "univ", "zara1", "zara2", None}, method
        for r in got.itertuples():
            want = (r.variant, r.tau, r.sigma_heading, r.sigma_speed) if has_tau else \
                (r.variant, r.sigma_heading, r.sigma_speed)
            got_row = table[None if r.scene == "all" else r.scene]
            assert got_row[0] == want[0] and got_row[1:] == pytest.approx(want[1:]), (method, r.scene)


def _calibration_script():
    """experiments/calibrate_samplers.py as a module (its constants and its row functions)."""
    path = Path(__file__).resolve().parents[2] / "experiments" / "calibrate_samplers.py"
    spec = importlib.util.spec_from_file_location("calibrate_samplers", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _csv_row(df, method, scene, **values):
    got = df[(df.method == method) & (df.scene == scene)]
    for col, v in values.items():
        got = got[got[col] == v] if isinstance(v, str) else got[np.isclose(got[col], v)]
    assert len(got) == 1, (method, scene, values)
    return got.iloc[0]


def test_calibration_csv_rows_are_what_the_script_computes():
    """results/calibration.csv recomputed on its smallest case (univ's validation split) by the
    script's own functions and constants: cvm's chosen point, two of its grid neighbours and the
    reference row of cvm on the step methods' subsample. The CSV keeps 5 significant digits."""
    cal = _calibration_script()
    df = pd.read_csv(CALIBRATION)
    window = WindowConfig(pred_len=cal.HORIZON)
    full = scene_batch("univ", "val", window)
    variant, sh, ss = CVM_NOISE["univ"]
    points = [(variant, sh, ss), ("walk", 0.1, ss), ("constant", sh, ss)]
    got = {}
    for v, a, b in points:
        smp = noisy_constant_velocity(jnp.asarray(full.obs, jnp.float32), row_keys(full, cal.SEED), jnp.float32(a),
                                      jnp.float32(b), k=cal.SAMPLES, p=cal.HORIZON, walk=v == "walk")
        row = _csv_row(df, "cvm", "univ", variant=v, sigma_heading=a, sigma_speed=b)
        assert row.n == full.size
        got[v, a, b] = cal.nll(smp, full)
        assert got[v, a, b] == pytest.approx(row.nll, rel=1e-4), (v, a, b)
    assert min(got, key=got.get) == points[0]
    sub = full.take(np.arange(0, full.size, cal.MAP_STRIDE))
    smp = noisy_constant_velocity(jnp.asarray(sub.obs, jnp.float32), row_keys(sub, cal.SEED), jnp.float32(sh),
                                  jnp.float32(ss), k=cal.SAMPLES, p=cal.HORIZON, walk=variant == "walk")
    row = _csv_row(df, cal.SAME, "univ")
    assert row.n == sub.size and cal.nll(smp, sub) == pytest.approx(row.nll, rel=1e-4)


@pytest.mark.slow  # a map sampling run of 339 windows x 20 samples (about 40 s)
def test_calibration_csv_map_row_is_what_the_script_computes():
    """pfmap's chosen map-sampler point on univ, recomputed by the script's ``_map_point``."""
    cal = _calibration_script()
    df = pd.read_csv(CALIBRATION)
    window = WindowConfig(pred_len=cal.HORIZON)
    full = scene_batch("univ", "val", window)
    sub = full.take(np.arange(0, full.size, cal.MAP_STRIDE))
    variant, tau, sh, ss = MAP_SAMPLER["pfmap"]["univ"]
    model = model_from_context(methods.Context(window=window, scene="univ"))
    nll, fallback = cal._map_point(model, sub, row_keys(sub, cal.SEED), variant, tau, sh, ss)
    row = _csv_row(df, "pfmap", "univ", variant=variant, tau=tau, sigma_heading=sh, sigma_speed=ss)
    assert row.n == sub.size
    assert nll == pytest.approx(row.nll, rel=1e-4) and fallback == pytest.approx(row.fallback, rel=1e-4)

