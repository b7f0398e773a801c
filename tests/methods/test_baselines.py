"""Linear and constant-velocity baselines: hand values, equivariance, the docs/method.md check."""
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings, strategies as st

from pfmap_jax import methods
from pfmap_jax.data.windows import WindowConfig, windows_from_frame
from pfmap_jax.harness.evaluate import evaluate
from pfmap_jax.methods.baselines import constant_velocity, linear


def test_hand_values():
    obs = jnp.array([[[0.0, 0.0], [1.0, 0.5], [2.0, 1.0]]])
    np.testing.assert_allclose(constant_velocity(obs, p=2)[0], [[3.0, 1.5], [4.0, 2.0]])
    np.testing.assert_allclose(linear(obs, p=2)[0], [[3.0, 1.5], [4.0, 2.0]], atol=1e-6)
    # noisy middle point: LS line through (0,0),(1,1),(2,0): slope 0 in y, mean 1/3
    obs2 = jnp.array([[[0.0, 0.0], [1.0, 1.0], [2.0, 0.0]]])
    np.testing.assert_allclose(linear(obs2, p=1)[0], [[3.0, 1.0 / 3.0]], atol=1e-6)
    np.testing.assert_allclose(constant_velocity(obs2, p=1)[0], [[3.0, -1.0]])


def _scene(seed):
    rng = np.random.default_rng(seed)
    rows = []
    for a in range(3):
        start, vel = rng.normal(size=2) * 3, rng.normal(size=2)
        for k in range(10):
            x, y = start + vel * k + rng.normal(size=2) * 0.1
            rows.append((k * 10, a, x, y))
    return pd.DataFrame(rows, columns=["frame", "agent_id", "x", "y"])


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), angle=st.floats(-np.pi, np.pi), tx=st.floats(-50, 50), ty=st.floats(-50, 50))
def test_rigid_motion_equivariance(seed, angle, tx, ty):
    df = _scene(seed)
    c, s = np.cos(angle), np.sin(angle)
    moved = df.copy()
    moved["x"] = c * df["x"] - s * df["y"] + tx
    moved["y"] = s * df["x"] + c * df["y"] + ty
    cfg = WindowConfig(obs_len=4, pred_len=3)
    ctx = methods.Context(window=cfg)
    b0, b1 = windows_from_frame(df, cfg), windows_from_frame(moved, cfg)
    rot = np.array([[c, -s], [s, c]])
    for name in ["linear", "cvm"]:
        pred = methods.make(name, ctx)
        expected = pred(b0) @ rot.T + np.array([tx, ty])
        np.testing.assert_allclose(pred(b1), expected, atol=2e-4)


@pytest.mark.slow  # dataset-wide or a second route to a default check; kept for -m slow (suite time)
def test_method_md_check_on_real_test_sets():
    ev = evaluate(["cvm", "linear"], horizons=[12], progress=False)
    t = ev.table.set_index(["scene", "method"])
    expected = {
        "cvm": {"eth": (0.995, 2.234), "hotel": (0.323, 0.617), "univ": (0.524, 1.165),
                "zara1": (0.431, 0.960), "zara2": (0.326, 0.728), "avg": (0.520, 1.141)},
        "linear": {"eth": (1.021, 2.184), "hotel": (0.256, 0.468), "univ": (0.737, 1.429),
                   "zara1": (0.609, 1.192), "zara2": (0.458, 0.896), "avg": (0.616, 1.234)},
    }
    for method, per in expected.items():
        for scene, (ade, fde) in per.items():
            row = t.loc[(scene, method)]
            assert round(row["ade"], 3) == pytest.approx(ade, abs=1e-9), (scene, method)
            assert round(row["fde"], 3) == pytest.approx(fde, abs=1e-9), (scene, method)
    assert [ev.samples[(s, 12)] for s in ["eth", "hotel", "univ", "zara1", "zara2"]] == [181, 1053, 24334, 2253, 5833]


def test_single_protocol_against_method_md():
    """docs/method.md s.1: windows with a single fully present agent counting too."""
    ev = evaluate(["cvm"], horizons=[12], protocol="single", progress=False)
    t = ev.table.set_index(["scene", "method"])
    assert ev.protocol == "single" and ev.samples[("eth", 12)] == 364
    for scene, (ade, fde) in {"eth": (1.075, 2.282), "avg": (0.534, 1.148)}.items():
        assert round(t.loc[(scene, "cvm"), "ade"], 3) == pytest.approx(ade, abs=1e-9), scene
        assert round(t.loc[(scene, "cvm"), "fde"], 3) == pytest.approx(fde, abs=1e-9), scene
    sgan = dict(zip(["eth", "hotel", "univ", "zara1", "zara2"], [181, 1053, 24334, 2253, 5833]))
    assert all(ev.samples[(s, 12)] >= n for s, n in sgan.items())  # single keeps every sgan window
