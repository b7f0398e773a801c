"""The scene memory's terms in ``pfmap_plus`` (``maps.memory`` called from ``models.plus``):
no memory is the model without it, bit for bit; the terms read the world layers through each
query's own frame, so they bend the goal and cheapen the lanes where the memory says."""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from pfmap_jax import methods
from pfmap_jax.data.readers import bundled_obstacles, read_trajectories, split_files
from pfmap_jax.data.windows import WindowConfig, windows_from_frame
from pfmap_jax.maps.memory import build_layers, cell_factor, device_layers, memory_goal, memory_params

WIN = WindowConfig(pred_len=12)


def zara_val_windows(n=300):
    path = next(p for p in split_files("zara1", "val") if "zara02" in p.name)
    b = windows_from_frame(read_trajectories(path), WIN, name="crowds_zara02",
                           obstacles=bundled_obstacles("crowds_zara02"))
    return b.take(np.arange(min(n, b.size)))


@pytest.fixture(scope="module")
def zara():
    mem = build_layers([read_trajectories(p) for p in split_files("zara1", "train") if "zara03" in p.name], 10)
    return zara_val_windows(), mem


def run(batch, scene, memory=None, options=()):
    return np.asarray(methods.make("pfmap_plus", methods.Context(window=WIN, scene=scene, memory=memory,
                                                                 options=tuple(options)))(batch))


def test_no_memory_is_the_model_without_it_bit_for_bit(zara):
    batch, mem = zara
    plain = run(batch, "zara1")
    zero = (("memory_w", 0), ("memory_density_w", 0), ("memory_goal_w", 0))
    np.testing.assert_array_equal(run(batch, "zara1", mem, zero), plain)
    # a scene whose table row is all 0 (eth: its site has no other recording) ignores a memory
    np.testing.assert_array_equal(run(batch, "eth", mem), run(batch, "eth"))
    # and the terms do move it when weighted
    moved = run(batch, "zara1", mem, (("memory_goal_w", 0.25),))
    assert np.abs(moved - plain).max() > 0.05


def lane(vx, vy, y0=0.0, n_agents=6, spacing=0.05):
    """Agents walking (vx, vy) metres per step from x = -4, side by side from y = y0."""
    rows = []
    for k in range(n_agents):
        t = np.arange(40)
        rows.append(pd.DataFrame({"frame": 10 * t + 400 * k, "agent_id": float(k),
                                  "x": -4.0 + vx * t, "y": y0 + spacing * k + vy * t}))
    return pd.concat(rows)


def test_goal_follows_the_flow_in_every_frame():
    mem = device_layers(build_layers([lane(0.3, 0.3, y0=-8.0, n_agents=48, spacing=0.25)], 10))  # north-east
    s = jnp.asarray(0.4 * np.arange(1, 13), jnp.float32)
    for theta in (0.0, 0.7, 2.0):  # the agent heads east; its frame rotated by theta in the world
        c, si = np.cos(theta), np.sin(theta)
        rot = jnp.asarray([[c, -si], [si, c]], jnp.float32)
        # the agent at world (0, 0) heading world east: in its frame the heading is R^T east
        head = rot.T @ jnp.asarray([1.0, 0.0], jnp.float32)
        origin = jnp.zeros(2, jnp.float32)
        straight = memory_goal(mem, memory_params(goal_w=0.0), origin, rot, jnp.zeros(2), head, s)
        np.testing.assert_allclose(rot @ straight, [4.8, 0.0], atol=1e-4)
        bent = rot @ memory_goal(mem, memory_params(goal_w=0.5), origin, rot, jnp.zeros(2), head, s)
        assert bent[1] > 1.0 and bent[0] > 1.0 and np.linalg.norm(bent) <= 4.8 + 1e-4
        # against the flow (heading west) nothing agrees: the straight line
        west = memory_goal(mem, memory_params(goal_w=0.5), origin, rot, jnp.zeros(2), -head, s)
        np.testing.assert_allclose(rot @ west, [-4.8, 0.0], atol=1e-4)


def test_lanes_heading_the_agents_way_are_cheaper():
    mem = device_layers(build_layers([lane(0.4, 0.0, y0=1.0)], 10))  # a lane along y ~ 1.1, heading east
    centres = jnp.asarray([[[2.0, 1.1], [2.0, -3.0]]], jnp.float32)  # [1, 2, 2]: on the lane, far off it
    eye, o = jnp.eye(2, dtype=jnp.float32), jnp.zeros(2, jnp.float32)
    east, west = jnp.asarray([1.0, 0.0]), jnp.asarray([-1.0, 0.0])
    f = np.asarray(cell_factor(mem, memory_params(path_w=1.0), o, eye, centres, east))[0]
    assert f[0] < 0.6 and f[1] == 1.0
    # heading against the lane: the lane term gives nothing, the density term still does
    assert float(cell_factor(mem, memory_params(path_w=1.0), o, eye, centres, west)[0, 0]) == 1.0
    assert float(cell_factor(mem, memory_params(density_w=1.0), o, eye, centres, west)[0, 0]) < 0.6
    np.testing.assert_array_equal(cell_factor(mem, memory_params(), o, eye, centres, east), 1.0)
