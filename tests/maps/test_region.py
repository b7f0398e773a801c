"""The neighbour region of docs/method.md s.2 (maps.region): membership, the personal distance,
and the paper model's option (default unchanged, the option removes far neighbours)."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pfmap_jax.errors import DataError
from pfmap_jax.maps import region as rg
from pfmap_jax.maps.query import query_map as _query_map
from pfmap_jax.params import MapConfig, default_params
from pfmap_jax.types import Query


def _rect_np(x, y, region):
    """Independent membership rule, written from docs/method.md s.2 (7 m x 3.5 m)."""
    if region == "all":
        return True
    if abs(y) > 1.75:
        return False
    return -3.5 <= x <= 3.5  # centred


@pytest.mark.parametrize("region", rg.NEIGHBOUR_REGIONS)
def test_membership_matches_the_rectangle(region):
    rng = np.random.default_rng(0)
    pts = rng.uniform([-9, -3], [9, 3], (400, 2)).astype(np.float32)
    pts[:6] = [[3.5, 1.75], [-3.5, -1.75], [7.0, 0.0], [0.0, 0.0], [3.5001, 0], [0, -1.7501]]  # borders
    got = np.asarray(rg.in_region(jnp.asarray(pts), region))
    want = np.array([_rect_np(float(x), float(y), region) for x, y in pts])
    np.testing.assert_array_equal(got, want)


def test_mask_keeps_whole_tracks_by_the_last_seen_position():
    obs = jnp.zeros((8, 2)).at[:, 0].set(jnp.linspace(-2.8, 0, 8))
    nbr = jnp.zeros((4, 8, 2))
    nbr = nbr.at[0].set(jnp.stack([jnp.linspace(-10, 1, 8), jnp.zeros(8)], -1))  # ends 1 m ahead
    nbr = nbr.at[1].set(jnp.stack([jnp.linspace(0, -5, 8), jnp.zeros(8)], -1))  # ends 5 m behind
    nbr = nbr.at[2].set(jnp.stack([jnp.full(8, 2.0), jnp.full(8, 1.0)], -1))  # beside, seen early only
    nbr = nbr.at[3].set(jnp.stack([jnp.full(8, 5.0), jnp.zeros(8)], -1))  # 5 m ahead
    mask = jnp.ones((4, 8), bool).at[2, 4:].set(False)
    cen = np.asarray(rg.region_mask(obs, nbr, mask, "centred"))
    assert cen[0].all() and not cen[1].any() and cen[2].sum() == 4 and not cen[3].any()
    np.testing.assert_array_equal(np.asarray(rg.region_mask(obs, nbr, mask, "all")), np.asarray(mask))


def test_region_distance_by_hand():
    obs = jnp.zeros((8, 2))
    nbr = jnp.zeros((2, 8, 2)).at[0, :, 0].set(1.0).at[1, :, 1].set(3.0)  # 1 m ahead; 3 m left (outside)
    mask = jnp.ones((2, 8), bool).at[0, :4].set(False)
    d = float(rg.region_distance(obs, nbr, mask, "centred"))
    assert d == pytest.approx(1.0)  # only the steps where the first one is seen (and inside) count
    assert float(rg.region_distance(obs, nbr, mask, "all")) == pytest.approx((4 * 3.0 + 4 * 1.0) / 8)
    assert float(rg.region_distance(obs, nbr, mask.at[0].set(False), "centred")) == 0.0  # nobody inside


query_map = jax.jit(_query_map, static_argnums=1)


def _query(rng):
    f, K = 8, 6
    obs = np.zeros((f, 2), np.float32)
    obs[:, 0] = np.linspace(-3.0, 0, f)
    nbr = rng.uniform([-8, -4], [8, 4], (K, 1, 2)).astype(np.float32) + np.zeros((K, f, 2), np.float32)
    nbr[0] = [1.0, 0.3]  # one surely inside
    L = 16
    hist = np.zeros((L, 2), np.float32)
    hist[-f:] = obs
    z = lambda *s: jnp.zeros(s)  # noqa: E731
    return Query(jnp.asarray(obs), jnp.asarray(nbr), jnp.ones((K, f), bool), jnp.asarray(hist),
                 jnp.zeros(L, bool).at[-f:].set(True), jnp.full(L, 2.0), z(2, 4), jnp.zeros(2, bool),
                 z(1, 3), jnp.zeros(1, bool), jnp.asarray(8, jnp.int32))


def test_paper_default_is_all_and_the_option_changes_the_map():
    assert MapConfig().neighbour_region == "all"
    with pytest.raises(DataError):
        MapConfig(neighbour_region="around")
    q = _query(np.random.default_rng(1))
    params = default_params()
    cand, cmask = jnp.zeros((3, 12, 2)), jnp.zeros(3, bool)
    base = query_map(params, MapConfig(), q, cand, cmask)
    cen = query_map(params, MapConfig(neighbour_region="centred"), q, cand, cmask)
    keep = np.asarray(rg.region_mask(q.obs, q.nbr, q.nbr_mask, "centred"))
    only = query_map(params, MapConfig(), q._replace(nbr_mask=jnp.asarray(keep)), cand, cmask)
    np.testing.assert_array_equal(np.asarray(cen.fmap.terms.neighbours), np.asarray(only.fmap.terms.neighbours))
    assert float(base.person.d) == pytest.approx(2.0) and float(cen.person.d) != float(base.person.d)
    with jax.debug_nans(True):
        far = q._replace(nbr_mask=jnp.zeros_like(q.nbr_mask))
        out = query_map(params, MapConfig(neighbour_region="centred"), far, cand, cmask)
        assert float(out.person.d) == 0.0 and np.isfinite(np.asarray(out.fmap.weights)).all()
