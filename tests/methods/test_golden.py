"""Golden predictions (mctx style): 20 bundled hotel queries per method, each row with its own
mask pattern and junk behind every mask, replayed through the jitted methods and compared
with the committed ``tests/methods/golden/predictions.json`` (written by ``tests/methods/golden/make_golden.py``
from the code of the commit that wrote it).

Tolerance: ``ATOL`` = 0.1 mm in world coordinates. The methods compute in float32, so on
the machine that wrote the file the arrays agree bit for bit; the slack is for another
CPU's vectorisation of the same float32 arithmetic. Any change of behaviour moves a
prediction by far more: a path by a cell (0.2 m), a destination by millimetres at least.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pfmap_jax import methods
from pfmap_jax.data.windows import WindowConfig, scene_batch

GOLDEN = Path(__file__).resolve().parent / "golden" / "predictions.json"
SCENE, HORIZON, N_QUERIES = "hotel", 8, 20
METHODS = ("cvm", "linear", "sim1", "simk", "pfmap", "pfmap_plus", "kinematic")
# the speed model on the last displacement, reachable by option whatever the velocity table says
LAST = (("velocity", "last"), ("jitter_debias", "0"))
VARIANTS = {f"{m} velocity=last": (m, LAST) for m in ("pfmap_plus", "kinematic")}
ATOL = 1e-4  # metres (see the module docstring)
WRITE_SEED, REPLAY_SEED = 10, 11  # junk behind the masks: the file's, and the replay's


def golden_batch(junk_seed: int):
    """The 20 queries: spread over hotel's test set, row ``i`` with its own masks.

    Row i keeps its first ``i % 5`` neighbours (the rest masked), every third row also
    loses each neighbour's first observed step, every second row loses the obstacles, and
    every fourth row its history older than 16 steps. Every masked entry (and the future,
    which no method may read) is then overwritten with junk drawn from ``junk_seed``; the
    file was written with ``WRITE_SEED`` and is replayed with ``REPLAY_SEED``, so a
    prediction that read a masked value would move.
    """
    window = WindowConfig(pred_len=HORIZON)
    full = scene_batch(SCENE, "test", window)
    b = full.take(np.linspace(0, full.size - 1, N_QUERIES).astype(int))
    i = np.arange(N_QUERIES)
    K, L = b.nbr.shape[1], b.hist.shape[1]
    nbr_mask = b.nbr_mask & (np.arange(K)[None, :] < (i % 5)[:, None])[..., None]
    nbr_mask[i % 3 == 0, :, 0] = False
    seg_mask = b.seg_mask & (i % 2 == 1)[:, None]
    circ_mask = b.circ_mask & (i % 2 == 1)[:, None]
    hist_mask = b.hist_mask.copy()
    hist_mask[i % 4 == 0, : L - 16] = False
    rng = np.random.default_rng(junk_seed)

    def junk(a, mask):
        noise = rng.uniform(-50.0, 50.0, a.shape)
        return np.where(mask.reshape(mask.shape + (1,) * (a.ndim - mask.ndim)), a, noise)

    return window, b._replace(
        nbr=junk(b.nbr, nbr_mask), nbr_mask=nbr_mask,
        seg=junk(b.seg, seg_mask), seg_mask=seg_mask,
        circ=junk(b.circ, circ_mask), circ_mask=circ_mask,
        hist=junk(b.hist, hist_mask), hist_mask=hist_mask,
        hist_nn=np.where(hist_mask, b.hist_nn, rng.uniform(0.0, 50.0, b.hist_nn.shape)),
        fut=rng.normal(scale=5.0, size=b.fut.shape),
    )


def predict_all(window, batch) -> dict:
    """Method name (and ``VARIANTS`` name) -> world-frame predictions [20, p, 2] of the golden batch."""
    ctx = methods.Context(window=window, scene=SCENE)
    out = {name: np.asarray(methods.make(name, ctx)(batch)) for name in METHODS}
    for name, (method, opts) in VARIANTS.items():
        out[name] = np.asarray(methods.make(method, methods.Context(window=window, scene=SCENE, options=opts))(batch))
    return out


@pytest.fixture(scope="module")
def replay():
    window, batch = golden_batch(REPLAY_SEED)
    return batch, predict_all(window, batch)


def test_golden_file_describes_this_replay():
    spec = json.loads(GOLDEN.read_text())
    _, batch = golden_batch(REPLAY_SEED)
    assert (spec["scene"], spec["horizon"], spec["atol_m"]) == (SCENE, HORIZON, ATOL)
    assert spec["junk_seed"] == WRITE_SEED != REPLAY_SEED
    assert spec["start_frame"] == batch.start_frame.tolist()
    assert spec["agent_id"] == batch.agent_id.tolist()
    assert sorted(spec["predictions"]) == sorted(METHODS + tuple(VARIANTS))


@pytest.mark.parametrize("name", METHODS + tuple(VARIANTS))
def test_predictions_match_the_golden_file(replay, name):
    want = np.asarray(json.loads(GOLDEN.read_text())["predictions"][name])
    _, got = replay
    assert got[name].shape == want.shape == (N_QUERIES, HORIZON, 2)
    np.testing.assert_allclose(got[name], want, rtol=0, atol=ATOL)


def test_rows_do_not_depend_on_the_rest_of_the_batch(replay):
    """The same queries in reverse order give the same rows (batch independence)."""
    batch, got = replay
    rev = np.arange(N_QUERIES)[::-1]
    back = predict_all(WindowConfig(pred_len=HORIZON), batch.take(rev))
    for name in METHODS + tuple(VARIANTS):
        np.testing.assert_allclose(back[name][::-1], got[name], rtol=0, atol=ATOL, err_msg=name)
