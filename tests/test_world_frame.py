"""types.to_world: the products-and-sums form gives the einsum's numbers bit for bit (signed
zeros included), for every leading shape the package uses."""
import numpy as np
import pytest

from pfmap_jax.types import to_world


@pytest.mark.parametrize("lead", [(), (7,), (3, 5)])
def test_to_world_is_the_einsum(lead):
    rng = np.random.default_rng(len(lead))
    rot = rng.normal(size=lead + (2, 2))
    loc = rng.normal(size=lead + (12, 2))
    org = rng.normal(size=lead + (2,))
    if lead:
        loc[..., :3, :] = -0.0
        org[..., :1, :] = 0.0
    want = np.einsum("...ij,...tj->...ti", rot, loc) + org[..., None, :]
    got = to_world(loc, org, rot)
    assert got.dtype == want.dtype and got.shape == want.shape
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(np.signbit(got), np.signbit(want))


def test_float32_predictions_are_promoted_like_the_einsum():
    rng = np.random.default_rng(9)
    loc = rng.normal(size=(4, 3, 2)).astype(np.float32)
    rot, org = rng.normal(size=(4, 2, 2)), rng.normal(size=(4, 2))
    np.testing.assert_array_equal(to_world(loc, org, rot), np.einsum("...ij,...tj->...ti", rot, loc) + org[:, None])
