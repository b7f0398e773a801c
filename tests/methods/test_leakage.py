"""Leakage guards: every method ignores the futures of the batch it predicts (its own
and its neighbours', which the windows carry for scoring), predicts the same from a
table cut after the last observed frame, and the database of a leave-one-out scene never
holds any part of that scene's test sequences."""
from pathlib import Path

import numpy as np
import pytest

from pfmap_jax import memo, methods
from pfmap_jax.data import database
from pfmap_jax.data.readers import SCENES, bundled_obstacles, file_stem, read_trajectories, split_files
from pfmap_jax.matching import similarity
from pfmap_jax.matching.similarity import DescriptorConfig
from pfmap_jax.data.windows import WindowConfig, concat, empty_batch, scene_batch, windows_from_frame
from pfmap_jax.types import Batch, Query, query_arrays

K_SAMPLES = 5


def _hotel(window):
    batch = scene_batch("hotel", "test", window)
    return batch.take(np.arange(0, batch.size, max(1, batch.size // 24))[:24])


def _outputs(predictor, batch):
    """The prediction and, for a method that samples, K_SAMPLES samples (seed 3)."""
    if predictor.can_sample:
        fc = predictor.predict(batch, samples=K_SAMPLES, seed=3)
        return fc.world, fc.samples
    return predictor(batch), None


def _same(a, b):
    np.testing.assert_array_equal(a[0], b[0])
    if a[1] is not None:
        np.testing.assert_array_equal(a[1], b[1])


def test_query_never_holds_a_future():
    assert not {"fut", "fut_known", "nbr_fut", "nbr_fut_mask"} & set(Query._fields)
    window = WindowConfig(pred_len=8)
    batch = _hotel(window)
    assert batch.nbr_fut_mask.any()  # the windows do carry the neighbours' futures
    rng = np.random.default_rng(1)
    noisy = batch._replace(fut=rng.normal(size=batch.fut.shape), nbr_fut=rng.normal(size=batch.nbr_fut.shape),
                           nbr_fut_mask=~batch.nbr_fut_mask)
    for a, b in zip(query_arrays(batch), query_arrays(noisy)):
        np.testing.assert_array_equal(a, b)


def _with_other_futures(batch, seed):
    """``batch`` with every future field replaced (the truth, whether it is known, the
    neighbours' and where they are seen) and every other field a fresh copy: no array of it is
    an object of ``batch``, so no cache keyed by array identity (``memo.IdentityCache``:
    descriptors, matches) can serve it ``batch``'s values."""
    rng = np.random.default_rng(seed)
    fresh = Batch(*(np.array(a, copy=True) for a in batch))
    return fresh._replace(fut=rng.normal(scale=5.0, size=batch.fut.shape),
                          fut_known=~batch.fut_known,
                          nbr_fut=rng.normal(scale=5.0, size=batch.nbr_fut.shape),
                          nbr_fut_mask=~batch.nbr_fut_mask)


def _check_ignores_futures(predictor, batch):
    """Raises AssertionError when ``predictor``'s outputs change with the futures of ``batch``."""
    clean = _outputs(predictor, batch)
    other = _with_other_futures(batch, 0)
    for a, b in zip(batch, other):
        assert a is not b and not np.shares_memory(a, b)
    _same(_outputs(predictor, other), clean)
    assert np.isfinite(clean[0]).all()
    assert clean[1] is None or np.isfinite(clean[1]).all()


@pytest.mark.parametrize("name", sorted(methods.available()))
def test_futures_are_never_read(name):
    window = WindowConfig(pred_len=8)
    batch = _hotel(window)
    assert batch.fut_known.all() and batch.nbr_fut_mask.any()
    _check_ignores_futures(methods.make(name, methods.Context(window=window, scene="hotel")), batch)


class _ReadsKnown:
    """Constant velocity, but a window whose future is known moves 1 cm: reads ``fut_known``."""

    can_sample = False

    def __init__(self, inner):
        self.inner = inner

    def __call__(self, batch):
        return np.asarray(self.inner(batch)) + 0.01 * np.asarray(batch.fut_known, float)[:, None, None]


def _leaky_descriptors(batch, cfg=DescriptorConfig()):
    """The matching descriptors of a query that had seen its own last future position."""
    seen = batch.obs + 0.3 * np.asarray(batch.fut, np.float32)[:, -1:]
    return similarity.descriptors(seen, batch.nbr, batch.nbr_mask, cfg=cfg)


def test_the_future_check_catches_a_leak(monkeypatch):
    """The check above fails for a method that reads a future: through ``fut_known``, and
    through the (cached) matching descriptors of Sim-1."""
    window = WindowConfig(pred_len=8)
    batch = _hotel(window)
    ctx = methods.Context(window=window, scene="hotel")
    with pytest.raises(AssertionError):
        _check_ignores_futures(_ReadsKnown(methods.make("cvm", ctx)), batch)
    sim1 = methods.make("sim1", ctx)
    _check_ignores_futures(sim1, batch)  # the same batch, matched honestly first: its entries are cached
    monkeypatch.setattr(similarity, "batch_descriptors", _leaky_descriptors)
    memo.clear_all()
    with pytest.raises(AssertionError):
        _check_ignores_futures(sim1, batch)


def _truncated_rows(batch, window):
    """The same samples re-windowed (prediction mode) from the source table cut after each
    one's last observed frame: a Batch whose row i is batch's row i."""
    (path,) = split_files("hotel", "test")
    df = read_trajectories(path)
    frames = np.unique(df["frame"].to_numpy())
    obst = bundled_obstacles(file_stem(path))
    parts = []
    for start, agent in zip(batch.start_frame, batch.agent_id):
        last = frames[np.searchsorted(frames, start) + window.obs_len - 1]
        cut = windows_from_frame(df[df["frame"] <= last], window, name=file_stem(path), obstacles=obst, future=False)
        (i,) = np.flatnonzero((cut.start_frame == start) & (cut.agent_id == agent))
        parts.append(cut.take([i]))
    return concat(parts)


@pytest.fixture(scope="module")
def truncated():
    window = WindowConfig(pred_len=8)
    batch = _hotel(window)
    return window, batch, _truncated_rows(batch, window)


def test_truncated_table_gives_the_same_predictor_inputs(truncated):
    window, batch, cut = truncated
    assert not cut.fut_known.any() and not cut.nbr_fut_mask.any()
    for name, a, b in zip(Query._fields, query_arrays(batch), query_arrays(cut)):
        np.testing.assert_array_equal(a, b, err_msg=name)
    np.testing.assert_array_equal(batch.origin, cut.origin)
    np.testing.assert_array_equal(batch.rotation, cut.rotation)


@pytest.mark.parametrize("name", sorted(methods.available()))
def test_truncated_table_gives_the_same_predictions(truncated, name):
    window, batch, cut = truncated
    predictor = methods.make(name, methods.Context(window=window, scene="hotel"))
    _same(_outputs(predictor, cut), _outputs(predictor, batch))


@pytest.mark.parametrize("scene", SCENES)
def test_database_reads_no_file_of_the_test_sequences(scene, monkeypatch):
    """What ``build_database`` reads, recorded (the windows are not built: cheap)."""
    read = []

    def record(path, window):
        read.append(Path(path))
        return empty_batch(window)

    monkeypatch.setattr(database, "_windows", record)
    window = WindowConfig(pred_len=12)
    files = tuple(str(p) for p in database.database_files(scene))  # what build_database(scene) builds from
    assert database._build.__wrapped__(files, window, DescriptorConfig()).size == 0  # the uncached function
    test_stems = {file_stem(p) for p in split_files(scene, "test")}
    assert read and len(test_stems) >= 1
    assert not {file_stem(p) for p in read} & test_stems, scene  # no part of a test sequence
    assert {p.parent.name for p in read} == {"train"}  # and no validation file either


def test_excluding_a_sequence_is_its_scenes_training_split():
    """The self-matching guard of ``pfmap predict`` (all bundled training files but the excluded
    sequences') gives, for a scene's test sequences, exactly that scene's training split."""
    for scene in SCENES:
        stems = {file_stem(p) for p in split_files(scene, "test")}
        assert database.database_files(None, exclude=frozenset(stems)) == split_files(scene, "train"), scene
    assert [p.name for p in database.database_files(None, exclude={"biwi_hotel"})] == [
        "biwi_eth_train.txt", "crowds_zara01_train.txt", "crowds_zara02_train.txt", "crowds_zara03_train.txt",
        "students001_train.txt", "students003_train.txt", "uni_examples_train.txt"]


def test_built_database_holds_no_test_sequence():
    window = WindowConfig(pred_len=8)  # the database the guard above used (cached)
    db = database.build_database("hotel", window)
    assert db.size > 1000
    assert not set(db.scene) & {file_stem(p) for p in split_files("hotel", "test")}


def test_scoring_protocol_never_changes_the_database(monkeypatch):
    """``--protocol single`` changes the scored windows only: the database is built from the
    sgan windows (at least two fully present agents) whatever the protocol."""
    single = WindowConfig(pred_len=12, protocol="single")
    sgan = WindowConfig(pred_len=12)
    seen = []
    monkeypatch.setattr(database, "_build", lambda files, window, desc: seen.append(window.protocol))
    database.build_database("zara1", single)
    database.build_database("zara1", sgan)
    assert seen == ["sgan", "sgan"]
    monkeypatch.undo()
    assert database.build_database("eth", single) is database.build_database("eth", sgan)
    # the two protocols do window the files differently, so the check above can fail
    f = database.database_files("eth")[0]
    from pfmap_jax.data.windows import load_file

    assert load_file(f, single).size > load_file(f, sgan).size


def _track_steps(df):
    """{(frame, x, y, next x, next y) in cm} of every agent's consecutive rows."""
    d = df.sort_values(["agent_id", "frame"], kind="stable")
    q = np.rint(d[["x", "y"]].to_numpy() * 100).astype(int)
    same = d.agent_id.to_numpy()[1:] == d.agent_id.to_numpy()[:-1]
    f = d.frame.to_numpy()[:-1][same]
    return set(zip(f, *q[:-1][same].T, *q[1:][same].T))


@pytest.mark.parametrize("scene", SCENES)
def test_scene_memory_holds_no_test_track(scene, monkeypatch):
    """``evaluate --memory auto``'s memory reads training files only, none of a test sequence,
    and no step of it (a frame and two consecutive positions of one agent, to 1 cm) is a step of
    the scene's test files (one position alone does coincide by chance: zara02/zara03 share one)."""
    from pfmap_jax.harness import memory as hmem

    read, real = [], hmem.read_trajectories

    def record(path):
        read.append(Path(path))
        return real(path)

    monkeypatch.setattr(hmem, "read_trajectories", record)
    mem = hmem.scene_memory(scene, "auto", note=lambda line: None)
    test_stems = {file_stem(p) for p in split_files(scene, "test")}
    assert (mem is None) == (not read)
    assert not {file_stem(p) for p in read} & test_stems
    assert {p.parent.name for p in read} <= {"train"}
    key = _track_steps
    test_rows = set().union(*(key(real(p)) for p in split_files(scene, "test")))
    for p in read:
        assert not key(real(p)) & test_rows, p


def test_futures_are_never_read_with_a_memory():
    from pfmap_jax.harness.memory import scene_memory

    window = WindowConfig(pred_len=8)
    batch = scene_batch("zara1", "test", window)
    batch = batch.take(np.arange(0, batch.size, batch.size // 24)[:24])
    ctx = methods.Context(window=window, scene="zara1", memory=scene_memory("zara1", note=lambda line: None),
                          options=(("memory_goal_w", 0.25), ("memory_w", 10.0), ("memory_density_w", 10.0)))
    _check_ignores_futures(methods.make("pfmap_plus", ctx), batch)
