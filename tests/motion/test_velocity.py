"""The speed model's velocity estimators (``motion.velocity``), their options, the selected
table and the synthetic tracker noise of ``harness.noise``."""
from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from pfmap_jax import methods
from pfmap_jax.data.windows import WindowConfig, scene_batch
from pfmap_jax.errors import DataError
from pfmap_jax.harness.evaluate import world_future
from pfmap_jax.harness.noise import noisy_frame, noisy_scene_batch
from pfmap_jax.methods.velocity_table import VELOCITY_KEYS, VELOCITY_LOSO, VELOCITY_POOLED, velocity_defaults
from pfmap_jax.motion import velocity as V
from pfmap_jax.motion.kinematics import straightness
from pfmap_jax.models.plus import MotionConfig, motion_params, own_speed_model
from pfmap_jax.types import to_world

SELECTION = Path(__file__).resolve().parents[2] / "results" / "velocity_selection.csv"
F = 8


def line(v=(0.4, 0.1), f=F, x0=(1.0, -2.0)):
    t = np.arange(f, dtype=np.float32)[:, None]
    return jnp.asarray(np.asarray(x0, np.float32) + t * np.asarray(v, np.float32))


def noisy_lines(n, sigma, seed=0, v=(0.4, 0.1)):
    rng = np.random.default_rng(seed)
    return jnp.asarray(np.asarray(line(v))[None] + rng.normal(0, sigma, (n, F, 2)).astype(np.float32))


def test_last_is_the_last_displacement():
    o = noisy_lines(1, 0.1)[0]
    np.testing.assert_array_equal(V.velocity(o, "last"), o[-1] - o[-2])


@pytest.mark.parametrize("m", range(1, F))
def test_ls_slope_is_exact_on_a_straight_walk(m):
    np.testing.assert_allclose(V.velocity(line(), "ls", m=m), [0.4, 0.1], atol=1e-5)


def test_slopes_rows_are_the_ls_windows():
    o = noisy_lines(1, 0.05, seed=3)[0]
    s = V.slopes(o)
    for m in range(1, F):
        np.testing.assert_allclose(s[m - 1], V.velocity(o, "ls", m=m), atol=1e-6)
        x = np.arange(m + 1)
        np.testing.assert_allclose(s[m - 1], np.polyfit(x, np.asarray(o[-m - 1:]), 1)[0], atol=1e-5)


def test_masked_slope_skips_unseen_positions_and_is_zero_with_one():
    o = np.asarray(line())
    w = np.ones(F, np.float32)
    w[[1, 4]] = 0
    junk = o.copy()
    junk[[1, 4]] = 99.0
    np.testing.assert_allclose(V.ls_slope(jnp.asarray(junk), jnp.asarray(w)), [0.4, 0.1], atol=1e-5)
    one = np.zeros(F, np.float32)
    one[-1] = 1
    np.testing.assert_array_equal(V.ls_slope(jnp.asarray(junk), jnp.asarray(one)), [0.0, 0.0])


def test_jitter_measures_the_noise_of_a_straight_walk():
    for sigma in (0.02, 0.05, 0.1):
        est = np.asarray(jax.vmap(V.jitter)(noisy_lines(4000, sigma, seed=1)))
        assert abs(np.sqrt(np.mean(est**2)) - sigma) < 0.05 * sigma, sigma
    assert float(V.jitter(line())) < 1e-5


def test_adaptive_keeps_the_last_displacement_on_a_clean_turning_track():
    t = np.arange(F)
    ang = 0.15 * t
    o = jnp.asarray(np.stack([np.cos(ang), np.sin(ang)], -1) * 3.0, jnp.float32)
    assert int(V.adaptive_window(o, 1.0)) == 1
    np.testing.assert_allclose(V.velocity(o, "adaptive"), o[-1] - o[-2], atol=1e-6)


def test_adaptive_takes_long_windows_on_a_jittery_straight_walk_and_errs_less():
    obs = noisy_lines(2000, 0.1, seed=2)
    m = np.asarray(jax.vmap(lambda o: V.adaptive_window(o, 1.0, 0.02))(obs))
    assert np.median(m) >= 5
    err = lambda rule: float(np.mean(np.linalg.norm(  # noqa: E731
        np.asarray(jax.vmap(lambda o: V.velocity(o, rule, 3, 1.0, 0.02))(obs)) - [0.4, 0.1], axis=-1)))
    assert err("adaptive") < 0.4 * err("last")


def test_floor_takes_small_jitter_out():
    obs = noisy_lines(500, 0.01, seed=4)
    free = np.asarray(jax.vmap(lambda o: V.adaptive_window(o, 1.0, 0.0))(obs))
    floored = np.asarray(jax.vmap(lambda o: V.adaptive_window(o, 1.0, 0.05))(obs))
    assert free.mean() > 1.5 and np.all(floored == 1)


def test_debiased_straightness_undoes_the_noise_of_a_straight_walk():
    obs = noisy_lines(2000, 0.1, seed=5, v=(0.2, 0.0))
    raw = np.asarray(jax.vmap(lambda o: straightness(o, 7))(obs))
    deb = np.asarray(jax.vmap(lambda o: V.debiased_straightness(o, 7, V.jitter(o)))(obs))
    assert raw.mean() < 0.85 and deb.mean() > 0.98
    assert float(V.debiased_straightness(line(), 7, 0.0)) == pytest.approx(float(straightness(line(), 7)))


def test_no_nan_for_a_standing_or_padded_track():
    still = jnp.zeros((F, 2), jnp.float32)
    padded = jnp.concatenate([jnp.zeros((5, 2)), jnp.array([[0.0, 0.0], [0.3, 0.0], [0.6, 0.1]])]).astype(jnp.float32)
    for o in (still, padded):
        for rule in V.VELOCITY_RULES:
            cfg = MotionConfig(velocity=rule, jitter_debias=True)
            s, head = own_speed_model(motion_params(), cfg, o)
            assert np.all(np.isfinite(s)) and np.all(np.isfinite(head)), rule
        g = jax.grad(lambda x: jnp.sum(V.velocity(x, "adaptive")))(o)
        assert np.all(np.isfinite(g))


def test_bad_settings_are_one_line_errors():
    with pytest.raises(DataError, match="velocity"):
        MotionConfig(velocity="median")
    with pytest.raises(DataError, match="jitter_floor"):
        MotionConfig(jitter_floor=-1.0)
    with pytest.raises(DataError, match="velocity_steps"):
        MotionConfig(velocity_steps=0)
    with pytest.raises(DataError, match="velocity"):
        methods.make("pfmap_plus", methods.Context(window=WindowConfig(), options=(("velocity", "median"),)))


def test_table_is_the_selection_file():
    sel = pd.read_csv(SELECTION).set_index("scene")
    rows = {**VELOCITY_LOSO, "POOLED": VELOCITY_POOLED}
    assert set(sel.index) == set(rows)
    for scene, row in rows.items():
        got = sel.loc[scene]
        assert row["velocity"] == got["velocity"] and row["velocity_steps"] == int(got["velocity_steps"])
        assert row["velocity_bias"] == float(got["velocity_bias"]) and row["jitter_floor"] == float(got["jitter_floor"])
        assert bool(row["jitter_debias"]) == bool(got["jitter_debias"]), scene
    assert [k for k, _ in velocity_defaults("zara1")] == list(VELOCITY_KEYS)
    assert velocity_defaults(None) == velocity_defaults("not a scene")


@pytest.mark.slow
def test_velocity_last_option_gives_the_last_displacement_model():
    """``--set velocity=last`` (with the table's other keys at their neutral values) is the
    speed model of the last displacement, whatever the table says."""
    w = WindowConfig(pred_len=12)
    b = scene_batch("hotel", "val", w).take(np.arange(0, 400, 20))
    opts = (("velocity", "last"), ("jitter_debias", "0"))
    for name in ("kinematic", "pfmap_plus"):
        ref = methods.make(name, methods.Context(window=w, scene="hotel", options=opts))(b)
        cfg_default = MotionConfig()
        assert cfg_default.velocity == "last" and not cfg_default.jitter_debias
        other = methods.make(name, methods.Context(window=w, scene="hotel", options=(("velocity", "ls"),)))(b)
        assert np.abs(np.asarray(ref) - np.asarray(other)).max() > 1e-3  # the option is read


def test_noise_keeps_the_windows_and_scores_against_the_clean_future():
    w = WindowConfig(pred_len=8)
    clean = scene_batch("eth", "val", w)
    b0, t0 = noisy_scene_batch("eth", "val", w, 0.0)
    np.testing.assert_allclose(t0, world_future(clean), atol=1e-9)
    np.testing.assert_array_equal(b0.obs, clean.obs)
    b1, t1 = noisy_scene_batch("eth", "val", w, 0.05)
    np.testing.assert_array_equal(b1.agent_id, clean.agent_id)
    np.testing.assert_array_equal(b1.start_frame, clean.start_frame)
    np.testing.assert_allclose(t1, t0)
    np.testing.assert_allclose(to_world(b1.fut, b1.origin, b1.rotation), t0, atol=1e-6)  # scorers see the clean future
    d = np.linalg.norm(to_world(b1.obs, b1.origin, b1.rotation) - to_world(clean.obs, clean.origin, clean.rotation),
                       axis=-1)
    assert 0.04 < np.sqrt(np.mean(d**2) / 2) < 0.06
    df = pd.DataFrame({"frame": [0, 1], "agent_id": [1.0, 1.0], "x": [0.0, 1.0], "y": [0.0, 0.0]})
    assert noisy_frame(df, 0.0, 1) is df
    a, c = noisy_frame(df, 0.1, 7), noisy_frame(df, 0.1, 7)
    pd.testing.assert_frame_equal(a, c)
