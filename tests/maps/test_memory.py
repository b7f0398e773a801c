"""The site table (``data.sites``) and the world-frame memory layers (``maps.memory``)."""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from pfmap_jax.data.readers import SCENES, file_stem, split_files
from pfmap_jax.data.sites import memory_files, site_of, sites
from pfmap_jax.errors import DataError
from pfmap_jax.maps.memory import build_layers, check_covers, flow_heading, flow_rollout, read


def test_every_bundled_sequence_has_one_site():
    stems = {file_stem(p) for s in SCENES for part in ("train", "val", "test") for p in split_files(s, part)}
    listed = [x for v in sites().values() for x in v]
    assert sorted(listed) == sorted(set(listed)) and set(listed) == stems
    assert site_of("crowds_zara02") == "zara" and site_of("uni_examples") == "students" and site_of("x") is None


def test_test_memory_is_the_sites_training_files():
    name = lambda d: {k: sorted(p.name for p in v) for k, v in d.items()}  # noqa: E731
    assert name(memory_files("zara1")) == {"crowds_zara01": ["crowds_zara02_train.txt", "crowds_zara03_train.txt"]}
    assert name(memory_files("univ")) == {"students001": ["uni_examples_train.txt"],
                                          "students003": ["uni_examples_train.txt"]}
    assert name(memory_files("eth")) == {"biwi_eth": []} and name(memory_files("hotel")) == {"biwi_hotel": []}


@pytest.mark.parametrize("scene", SCENES)
def test_no_memory_holds_a_test_sequence_or_its_own_recording(scene):
    tests = {file_stem(p) for p in split_files(scene, "test")}
    train = set(split_files(scene, "train"))
    for part in ("test", "val"):
        for stem, files in memory_files(scene, part).items():
            assert set(files) <= train
            assert not {file_stem(f) for f in files} & tests
            if part == "val":
                assert stem not in {file_stem(f) for f in files}  # leave one file out
            assert all(site_of(file_stem(f)) == site_of(stem) for f in files)
    with pytest.raises(DataError):
        memory_files(scene, "train")


def walk(x0, v, n, agent, frame0=0, step=10):
    return pd.DataFrame({"frame": frame0 + step * np.arange(n), "agent_id": float(agent),
                         "x": x0[0] + v[0] * np.arange(n), "y": x0[1] + v[1] * np.arange(n)})


def corridor():
    """Agents walking +x along y = 0 at 0.4 m per step, from x = 0 to 10."""
    return pd.concat([walk((0.0, 0.1 * k), (0.4, 0.0), 26, k, frame0=30 * k) for k in range(5)])


def test_layers_hold_where_which_way_and_how_fast():
    mem = build_layers([corridor()], frame_step=10)
    j = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    on, off = j([5.0, 0.2]), j([5.0, 6.0])
    assert float(read(jnp.asarray(mem.density), mem.lo, mem.cell, on)) > 0.5
    assert float(read(jnp.asarray(mem.density), mem.lo, mem.cell, off)) == 0.0
    h = np.asarray(read(jnp.asarray(mem.hist), mem.lo, mem.cell, on))
    assert h.argmax() == 0 and h[0] > 0.9 * h.sum()
    assert float(read(jnp.asarray(mem.speed), mem.lo, mem.cell, on)) == pytest.approx(0.4, abs=1e-4)
    # bilinear: continuous in the position
    a = np.asarray(read(jnp.asarray(mem.density), mem.lo, mem.cell, j([[5.0, 0.2], [5.01, 0.2]])))
    assert abs(a[0] - a[1]) < 0.05 * a[0]
    with pytest.raises(DataError, match="no track point"):
        build_layers([], frame_step=10)


def test_flow_heading_agrees_or_keeps_the_agents_own():
    mem = build_layers([corridor()], frame_step=10)
    x = jnp.asarray([5.0, 0.2], jnp.float32)
    d, c = flow_heading(mem, x, jnp.asarray([0.8, 0.6], jnp.float32))
    np.testing.assert_allclose(d, [1.0, 0.0], atol=1e-5)
    assert 0.5 < float(c) < 1.0
    d, c = flow_heading(mem, x, jnp.asarray([-1.0, 0.0], jnp.float32))  # against the flow: nothing agrees
    np.testing.assert_allclose(d, [-1.0, 0.0])
    assert float(c) == 0.0


def test_rollout_is_straight_without_weight_and_bends_with_the_flow():
    turn = pd.concat([walk((0.0, 0.0), (0.0, 0.4), 30, k, frame0=400 * k) for k in range(5)])  # walking +y
    mem = build_layers([turn], frame_step=10)
    x0, h0 = jnp.asarray([0.0, 2.0], jnp.float32), jnp.asarray([np.sqrt(0.5), np.sqrt(0.5)], jnp.float32)
    s = jnp.cumsum(jnp.full(12, 0.4, jnp.float32))
    straight, _ = flow_rollout(mem, x0, h0, s, 0.0)
    np.testing.assert_allclose(straight, np.asarray(x0) + np.asarray(s)[:, None] * np.asarray(h0), atol=1e-5)
    bent, hp = flow_rollout(mem, x0, h0, s, 1.0)
    assert float(hp[1]) > 0.9  # turned towards the memory's +y
    np.testing.assert_allclose(np.linalg.norm(np.diff(np.asarray(bent), axis=0), axis=-1), 0.4, atol=1e-5)


def test_a_memory_of_elsewhere_is_a_one_line_error():
    mem = build_layers([corridor()], frame_step=10)
    assert check_covers(mem, np.array([[5.0, 0.1], [50.0, 50.0]])) == 0.5
    with pytest.raises(DataError, match="covers none"):
        check_covers(mem, np.array([[100.0, 100.0]]))
