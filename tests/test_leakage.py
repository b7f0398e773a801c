"""Leakage guards: every method ignores the futures of the batch it predicts, and the
database of a leave-one-out scene never holds any part of that scene's test sequences."""
from pathlib import Path

import numpy as np
import pytest

from pfmap_jax import methods
from pfmap_jax.data import database
from pfmap_jax.data.readers import SCENES, file_stem, split_files
from pfmap_jax.data.windows import WindowConfig, empty_batch, scene_batch
from pfmap_jax.matching.similarity import DescriptorConfig


@pytest.mark.parametrize("name", sorted(methods.available()))
def test_futures_are_never_read(name):
    window = WindowConfig(pred_len=8)
    batch = scene_batch("hotel", "test", window)
    batch = batch.take(np.arange(0, batch.size, max(1, batch.size // 24))[:24])
    predictor = methods.make(name, methods.Context(window=window, scene="hotel"))
    clean = predictor(batch)
    rng = np.random.default_rng(0)
    noisy = batch._replace(fut=rng.normal(scale=5.0, size=batch.fut.shape))
    np.testing.assert_array_equal(predictor(noisy), clean)
    assert np.isfinite(clean).all()


@pytest.mark.parametrize("scene", SCENES)
def test_database_reads_no_file_of_the_test_sequences(scene, monkeypatch):
    """What ``build_database`` reads, recorded (the windows are not built: cheap)."""
    read = []

    def record(path, window):
        read.append(Path(path))
        return empty_batch(window)

    monkeypatch.setattr(database, "_windows", record)
    window = WindowConfig(pred_len=12)
    assert database._build.__wrapped__(scene, window, "train", DescriptorConfig()).size == 0  # uncached
    test_stems = {file_stem(p) for p in split_files(scene, "test")}
    assert read and len(test_stems) >= 1
    assert not {file_stem(p) for p in read} & test_stems, scene  # no part of a test sequence
    assert {p.parent.name for p in read} == {"train"}  # and no validation file either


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
    monkeypatch.setattr(database, "_build", lambda scene, window, part, desc: seen.append(window.protocol))
    database.build_database("zara1", single)
    database.build_database("zara1", sgan)
    assert seen == ["sgan", "sgan"]
    monkeypatch.undo()
    assert database.build_database("eth", single) is database.build_database("eth", sgan)
    # the two protocols do window the files differently, so the check above can fail
    f = database.database_files("eth")[0]
    from pfmap_jax.data.windows import load_file

    assert load_file(f, single).size > load_file(f, sgan).size
