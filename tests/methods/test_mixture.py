"""pfmap_plus's mixture sampler (methods.mixture): mix 0 is the noisy-steps sampler exactly,
the first slots are the matched futures where there are matches, reproducible from the seed,
no NaN on a standing agent, the option declared and checked, and the MIX table equal to what
experiments/calibrate_samplers.py chose on the validation splits."""
from __future__ import annotations

from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from pfmap_jax import methods
from pfmap_jax.data.database import build_database
from pfmap_jax.data.windows import WindowConfig, scene_batch
from pfmap_jax.errors import DataError
from pfmap_jax.harness.distribution import kde_nll
from pfmap_jax.matching.candidates import candidates, matcher_for
from pfmap_jax.methods import options as O
from pfmap_jax.methods.base import row_keys
from pfmap_jax.methods.mixture import MIX, mix_count, mixture_note, mixture_sampler
from pfmap_jax.methods.noisy_steps import STEP_NOISE, step_sampler
from pfmap_jax.types import Batch, to_local, to_world

CALIBRATION = Path(__file__).resolve().parents[2] / "results" / "calibration.csv"
NOISE = ("walk", 0.2, 0.3)


def _hotel(n=12):
    window = WindowConfig(pred_len=8)  # the leakage and golden tests' database (shared cache)
    batch = scene_batch("hotel", "test", window)
    return window, batch.take(np.arange(0, batch.size, batch.size // n)[:n])


def _curve(batch):
    """A toy model: the last observed displacement, turned 0.1 rad more at every step."""
    v = batch.obs[:, -1] - batch.obs[:, -2]
    head = np.arctan2(v[:, 1], v[:, 0])[:, None] + 0.1 * np.arange(1, 9)
    speed = np.linalg.norm(v, axis=-1)[:, None] + 0.05
    steps = np.stack([speed * np.cos(head), speed * np.sin(head)], axis=-1)
    return batch.obs[:, -1:] + np.cumsum(steps, axis=1), None


def _fake_candidates(batch, m):
    """Candidate j of a row is the point (100 + j, row) at every step; row 0's second is missing."""
    b, p = batch.size, batch.fut.shape[1]
    cand = np.zeros((b, m, p, 2), np.float32)
    cand[..., 0] = 100 + np.arange(m)[None, :, None]
    cand[..., 1] = np.arange(b)[:, None, None]
    mask = np.ones((b, m), bool)
    if m > 1:
        mask[0, 1] = False
    return cand, mask


def _never(batch, m):
    raise AssertionError("mix 0 must not match")


def test_mix_count_rounds_half_up_and_checks_its_range():
    assert [mix_count(x, 20) for x in (0, 0.1, 0.125, 0.7, 1)] == [0, 2, 3, 14, 20]
    assert mix_count(0.5, 1) == 1 and mix_count(0.49, 1) == 0
    for bad in (-0.1, 1.5):
        with pytest.raises(DataError) as err:
            mix_count(bad, 20)
        assert "\n" not in str(err.value)


def test_mix_zero_is_the_noisy_steps_sampler():
    _, batch = _hotel()
    keys = row_keys(batch, 3)
    want = step_sampler(_curve, NOISE)(batch, 7, keys)
    got = mixture_sampler(_curve, NOISE, 0.0, _never)(batch, 7, keys)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[2], want[2])  # the same samples, bit for bit
    assert mixture_note(NOISE, 0.0).startswith("noisy steps around the prediction")
    assert "matched futures" in mixture_note(NOISE, 0.5)


def test_mixture_slots_are_the_matches_then_the_steps():
    _, batch = _hotel()
    keys = row_keys(batch, 3)
    k, mix = 10, 0.3  # 3 matched slots
    steps = step_sampler(_curve, NOISE)(batch, k, keys)[2]
    pred, _, smp = mixture_sampler(_curve, NOISE, mix, _fake_candidates)(batch, k, keys)
    assert smp.shape == (batch.size, k, 8, 2) and np.isfinite(smp).all()
    cand, mask = _fake_candidates(batch, 3)
    np.testing.assert_array_equal(pred, _curve(batch)[0])  # the prediction untouched
    np.testing.assert_allclose(smp[:, 3:], steps[:, 3:], atol=1e-6)  # the rest: the same step draws
    for j in range(3):
        want = np.where(mask[:, j, None, None], cand[:, j], steps[:, j])
        np.testing.assert_allclose(smp[:, j], want, atol=1e-6)
    np.testing.assert_allclose(smp[0, 1], steps[0, 1], atol=1e-6)  # a missing match: its step sample
    with pytest.raises(DataError):
        mixture_sampler(_curve, NOISE, 1.2, _fake_candidates)


def test_mixture_is_reproducible_and_finite_on_a_standing_agent():
    window, batch = _hotel()
    stand = lambda b: (np.repeat(b.obs[:, -1:], 8, axis=1), None)  # noqa: E731  (the model stops every agent)
    still = lambda b, m: (np.zeros((b.size, m, 8, 2), np.float32), np.ones((b.size, m), bool))  # noqa: E731
    pr = methods.Predictor(_curve, mixture_sampler(_curve, NOISE, 0.5, _fake_candidates), "toy")
    fc = pr.predict(batch, samples=6, seed=4)
    # reproducible: a second predictor made on its own, on a copy of the batch sharing no array
    again = methods.Predictor(_curve, mixture_sampler(_curve, NOISE, 0.5, _fake_candidates), "toy")
    np.testing.assert_array_equal(again.predict(Batch(*(np.array(a, copy=True) for a in batch)), samples=6,
                                                seed=4).samples, fc.samples)
    assert not np.allclose(pr.sample(batch, 6, seed=5), fc.samples)  # the step slots follow the seed
    _, _, smp = mixture_sampler(stand, NOISE, 0.5, still)(batch, 6, row_keys(batch, 0))
    assert np.isfinite(smp).all() and np.ptp(smp, axis=1).max() < 1e-6  # every sample stands
    nll = np.asarray(kde_nll(smp, batch.fut))
    assert np.isfinite(nll).all()  # the KDE's jitter, never NaN


def test_pfmap_plus_mixture_uses_its_matches_and_mix_zero_its_steps():
    window, batch = _hotel(8)
    ctx = lambda opts: methods.Context(window=window, scene="hotel", options=opts)  # noqa: E731
    mixed = methods.make("pfmap_plus", ctx((("mix", "0.5"),)))
    plain = methods.make("pfmap_plus", ctx((("mix", "0"),)))
    fc, fp = mixed.predict(batch, samples=6, seed=2), plain.predict(batch, samples=6, seed=2)
    assert fc.samples.shape == (batch.size, 6, 8, 2) and np.isfinite(fc.samples).all()
    np.testing.assert_array_equal(fc.world, fp.world)  # the prediction does not depend on the sampler
    np.testing.assert_array_equal(fc.samples[:, 0], fc.world)  # sample 0 is the prediction itself
    np.testing.assert_allclose(fc.samples[:, 4:], fp.samples[:, 4:], atol=1e-5)
    db = build_database("hotel", window)
    cand, mask, _, _ = candidates(batch, db, matcher_for(db), 3, mode="fast", residual=True)
    assert mask.all()
    world = to_world(np.asarray(cand, np.float64).reshape(batch.size, -1, 2), batch.origin,
                                  batch.rotation).reshape(batch.size, 3, 8, 2)
    np.testing.assert_allclose(fc.samples[:, 1:4], world, atol=1e-4)  # then the 3 matches
    np.testing.assert_array_equal(mixed.sample(batch, 6, seed=2), fc.samples)
    assert "matched futures" in mixed.sampler_note


def test_mix_option_is_declared_once_and_checked():
    assert [o.key for o in O.OPTIONS].count("mix") == 1
    assert "mix" in O.keys_of("pfmap_plus") and "mix" not in O.keys_of("cvm")
    assert O.resolve("pfmap_plus", (("mix", "0.25"),))["mix"] == 0.25
    for bad in ("-0.1", "1.01", "nan", "x"):
        with pytest.raises(DataError):
            O.resolve("pfmap_plus", (("mix", bad),))
    with pytest.raises(DataError):
        O.resolve("cvm", (("mix", "0.5"),))


def test_mix_table_is_what_the_calibration_chose():
    df = pd.read_csv(CALIBRATION)
    got = df[df.method == "pfmap_plus"]
    best = got.loc[got.groupby("scene")["nll"].idxmin()]
    assert set(MIX["pfmap_plus"]) == set(STEP_NOISE["pfmap_plus"]) == {"eth", "hotel", "univ", "zara1", "zara2", None}
    for r in best.itertuples():
        scene = None if r.scene == "all" else r.scene
        assert MIX["pfmap_plus"][scene] == pytest.approx(0.0 if pd.isna(r.mix) else r.mix), r.scene


@pytest.mark.slow  # pfmap_plus on 339 windows and univ's leave-one-out candidates (about 2 min)
def test_calibration_csv_mixture_row_is_what_the_script_computes():
    """pfmap_plus's chosen mixture point on univ (the smallest case), recomputed as
    experiments/calibrate_samplers.py makes it: its own prediction, its validation candidates,
    noisy steps, the mix. To 1e-3: the calibration ran before the path's tie rule settled
    (pfmap_plus's predictions moved by under a centimetre)."""
    import importlib.util

    path = Path(__file__).resolve().parents[2] / "experiments" / "calibrate_samplers.py"
    spec = importlib.util.spec_from_file_location("calibrate_samplers", path)
    cal = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cal)
    df = pd.read_csv(CALIBRATION)
    window = WindowConfig(pred_len=cal.HORIZON)
    full = scene_batch("univ", "val", window)
    b = full.take(np.arange(0, full.size, cal.MAP_STRIDE))
    variant, sh, ss = STEP_NOISE["pfmap_plus"]["univ"]
    mx = MIX["pfmap_plus"]["univ"]
    # the calibration ran with the last displacement as the velocity (the default then)
    ctx = methods.Context(window=window, scene="univ", options=(("velocity", "last"),))
    world = methods.make("pfmap_plus", ctx)(b)
    mean = jnp.asarray(to_local(world, b.origin, b.rotation), jnp.float32)
    start, keys = jnp.asarray(b.obs[:, -1], jnp.float32), row_keys(b, cal.SEED)
    cand, mask = cal.val_candidates(b, "univ", window)
    smp = cal.noisy_steps(mean, start, keys, jnp.float32(sh), jnp.float32(ss), k=cal.SAMPLES, walk=variant == "walk")
    smp = cal.mix_samples(smp, cand, mask, m=mix_count(mx, cal.SAMPLES))
    row = df[(df.method == "pfmap_plus") & (df.scene == "univ") & (df.variant == variant)
             & np.isclose(df.sigma_heading, sh) & np.isclose(df.sigma_speed, ss) & np.isclose(df.mix, mx)]
    assert len(row) == 1 and row.iloc[0].n == b.size
    assert cal.nll(smp, b) == pytest.approx(row.iloc[0].nll, rel=1e-3, abs=1e-3)

