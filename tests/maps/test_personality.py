"""Personality features (l, v, d): hand values, edge cases, invariances, batching."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pfmap_jax.maps.personality import Personality, pack_history, personalities, personality, segment_linearity


_personality = jax.jit(personality, static_argnames=("f", "min_points", "still_eps", "d_alone"))


def _run(hist, mask=None, nn=None, **kw):
    hist = np.asarray(hist, np.float32)
    L = hist.shape[0]
    mask = np.ones(L, bool) if mask is None else np.asarray(mask, bool)
    nn = np.full(L, np.inf, np.float32) if nn is None else np.asarray(nn, np.float32)
    out = _personality(jnp.asarray(hist), jnp.asarray(mask), jnp.asarray(nn), **kw)
    return Personality(*(float(x) for x in out))


def _zigzag(n, dx=1.0, amp=0.5):
    return np.stack([np.arange(n) * dx, (np.arange(n) % 2) * amp], -1)


def test_straight_line_has_zero_linearity_in_any_direction():
    t = np.arange(8)[:, None] * 0.4
    for ang in (0.0, 0.7, 2.0, -2.9):
        track = t * np.array([np.cos(ang), np.sin(ang)]) + np.array([3.0, -1.0])
        out = _run(track, f=8)
        assert out.l == pytest.approx(0.0, abs=1e-3)
        assert out.v == pytest.approx(0.4, abs=1e-5)


def test_zigzag_hand_value():
    # 5 points (0,0) (1,.5) (2,0) (3,.5) (4,0): chord along x of length 4, max |y| 0.5
    # -> 0.5 / 4 * 100 = 12.5.
    out = _run(_zigzag(5), f=5)
    assert out.l == pytest.approx(12.5, rel=1e-5)
    # mean step length sqrt(1 + 0.25)
    assert out.v == pytest.approx(np.sqrt(1.25), rel=1e-5)


def test_linearity_measured_against_the_chord_not_the_x_axis():
    # Straight segment then a kink; rotated 90 degrees the value must not change.
    pts = np.array([[0, 0], [1, 0.2], [2, 0.0], [3, -0.6], [4, 0.0]], np.float32)
    rot = np.array([[0, -1], [1, 0]], np.float32)
    a = _run(pts, f=5).l
    b = _run(pts @ rot.T, f=5).l
    assert a == pytest.approx(15.0, rel=1e-5)  # 0.6 / 4 * 100
    assert b == pytest.approx(a, rel=1e-5)


def test_stationary_is_minus_one_and_loop_is_zero():
    still = np.tile([[2.0, 3.0]], (8, 1))
    out = _run(still, f=8)
    assert out.l == -1.0 and out.v == 0.0
    loop = np.array([[0, 0], [1, 0], [1, 1], [0, 0]], np.float32)  # chord 0, but it moved
    assert _run(loop, f=4).l == 0.0
    assert float(jax.jit(segment_linearity)(jnp.asarray(loop), jnp.ones(4, bool))) == 0.0


def test_segments_are_aligned_to_the_end_and_averaged():
    # 16 points: the older 8 straight, the recent 8 a zig-zag of known value.
    old = np.stack([np.arange(8) * 0.5 - 10.0, np.zeros(8)], -1)
    recent = _zigzag(8, dx=0.5, amp=0.35)  # chord 3.5 along x, max |y - y'| ...
    # chord from (0,0) to (3.5, 0.35): compute the reference in the chord frame by hand.
    a, b = recent[0], recent[-1]
    u = (b - a) / np.linalg.norm(b - a)
    lat = np.abs(u[0] * (recent[:, 1] - a[1]) - u[1] * (recent[:, 0] - a[0]))
    ref = lat.max() / np.linalg.norm(b - a) * 100
    out = _run(np.concatenate([old, recent]), f=8)
    assert out.l == pytest.approx(ref / 2, rel=1e-4)


def test_short_oldest_segment_counts_only_with_enough_points():
    # 10 points, f = 8: the oldest segment has 2 points (always 0); the recent one 12.5.
    pts = np.concatenate([np.array([[-2.0, 0.0], [-1.0, 0.0]]), _zigzag(5) * [0.5, 1.0]])
    pts = np.concatenate([pts, np.array([[2.5, 0.5], [3.0, 0.0], [3.5, 0.5]])])
    assert pts.shape == (10, 2)
    full = _run(pts[2:], f=8).l
    assert _run(pts, f=8, min_points=3).l == pytest.approx(full, rel=1e-5)
    assert _run(pts, f=8, min_points=2).l == pytest.approx(full / 2, rel=1e-5)


def test_masked_steps_are_ignored():
    track = np.stack([np.arange(8) * 0.3, np.zeros(8)], -1)
    padded = np.concatenate([np.full((5, 2), 1e3), track])  # garbage under the mask
    mask = np.r_[np.zeros(5, bool), np.ones(8, bool)]
    nn = np.r_[np.zeros(5), np.full(8, 1.5)]
    a = _run(track, nn=np.full(8, 1.5), f=8)
    b = _run(padded, mask=mask, nn=nn, f=8)
    assert b.l == pytest.approx(a.l, abs=1e-5)
    assert b.v == pytest.approx(0.3, rel=1e-5) and b.d == pytest.approx(1.5)


def test_speed_of_constant_speed_track():
    ang = 1.1
    track = np.arange(20)[:, None] * 0.37 * np.array([np.cos(ang), np.sin(ang)])
    assert _run(track, f=8).v == pytest.approx(0.37, rel=1e-5)


def test_d_mean_over_finite_valid_steps_and_alone_fallback():
    track = np.stack([np.arange(5) * 0.3, np.zeros(5)], -1)
    nn = [1.0, 2.0, np.inf, 3.0, 100.0]
    mask = [True, True, True, True, False]
    assert _run(track, mask=mask, nn=nn, f=4).d == pytest.approx(2.0)
    alone = _run(track, nn=np.full(5, np.inf), f=4)
    assert alone.d == 0.0 and np.isfinite(alone.d)
    assert _run(track, nn=np.full(5, np.inf), f=4, d_alone=1.7).d == pytest.approx(1.7)


@settings(max_examples=15, deadline=None)
@given(
    ang=st.floats(-np.pi, np.pi),
    shift=st.tuples(st.floats(-20, 20), st.floats(-20, 20)),
    seed=st.integers(0, 2**16),
)
def test_rotation_and_translation_invariance(ang, shift, seed):
    rng = np.random.default_rng(seed)
    steps = rng.normal([0.4, 0.0], 0.15, size=(19, 2))
    track = np.concatenate([np.zeros((1, 2)), np.cumsum(steps, 0)]).astype(np.float32)
    nn = rng.uniform(0.5, 3, 20).astype(np.float32)
    R = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]], np.float32)
    a = _run(track, nn=nn, f=8)
    b = _run(track @ R.T + np.asarray(shift, np.float32), nn=nn, f=8)
    assert b.l == pytest.approx(a.l, rel=1e-3, abs=1e-2)
    assert b.v == pytest.approx(a.v, rel=1e-4)
    assert b.d == pytest.approx(a.d, rel=1e-6)


def test_no_nans_on_degenerate_histories():
    cases = [
        (np.zeros((12, 2)), np.ones(12, bool)),  # stationary
        (np.zeros((12, 2)), np.zeros(12, bool)),  # nothing valid
        (np.zeros((12, 2)), np.eye(12, dtype=bool)[3]),  # a single valid point
    ]
    with jax.debug_nans(True):
        for hist, mask in cases:
            out = jax.jit(personality)(jnp.asarray(hist, jnp.float32), jnp.asarray(mask),
                                       jnp.full(12, jnp.inf))
            assert all(np.isfinite(np.asarray(x)) for x in out)
        # gradients through a stationary history stay finite too
        grad = jax.jit(jax.grad(lambda h: sum(personality(h, jnp.ones(12, bool), jnp.ones(12)))))
        g = grad(jnp.zeros((12, 2)))
        assert np.all(np.isfinite(np.asarray(g)))


def test_batched_matches_unbatched_with_different_masks():
    rng = np.random.default_rng(0)
    B, L = 4, 20
    hist = np.cumsum(rng.normal([0.3, 0], 0.1, (B, L, 2)), axis=1).astype(np.float32)
    mask = np.ones((B, L), bool)
    mask[1, :9] = False
    mask[2, :] = False
    mask[3, :17] = False
    nn = rng.uniform(0.5, 2, (B, L)).astype(np.float32)
    nn[0, ::2] = np.inf
    batched = jax.jit(personalities)(hist, mask, nn)
    for b in range(B):
        single = _personality(hist[b], mask[b], nn[b])
        for x, y in zip(batched, single):
            np.testing.assert_allclose(np.asarray(x)[b], np.asarray(y), rtol=1e-6)


def test_pack_history_matches_stable_argsort():
    rng = np.random.default_rng(2)
    hist = rng.standard_normal((512, 64, 2)).astype(np.float32)
    mask = rng.random((512, 64)) < rng.random((512, 1))
    mask[0] = False
    mask[1] = True
    pts, msk = jax.jit(pack_history)(jnp.asarray(hist), jnp.asarray(mask))
    order = np.argsort(mask.astype(np.int32), axis=1, kind="stable")
    assert np.array_equal(np.asarray(msk), np.take_along_axis(mask, order, axis=1))
    assert np.array_equal(np.asarray(pts), np.take_along_axis(hist, order[..., None], axis=1))  # every slot
