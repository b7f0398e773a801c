"""The identity cache: hits by object identity (not equality), the oldest entry evicted first."""
import numpy as np
import pytest

from pfmap_jax.memo import IdentityCache


def test_hits_by_identity_and_extra_and_evicts_the_oldest():
    calls = []

    def make(tag):
        return lambda: calls.append(tag) or tag

    c = IdentityCache(2)
    a, b, e = np.zeros(3), np.zeros(3), np.ones(2)
    assert c.get((a,), make("a")) == "a" and c.get((a,), make("again")) == "a"
    assert c.get((b,), make("b")) == "b"  # equal to a, but another object
    assert c.get((a,), make("x"), extra=1) == "x"  # another extra: another entry, a's first one evicted
    assert len(c) == 2 and calls == ["a", "b", "x"]
    assert c.get((a,), make("a2")) == "a2"  # evicted: made again (b's entry goes)
    assert c.get((a, e), make("ae")) == "ae" and c.get((a, e), make("no")) == "ae"
    c.clear()
    assert len(c) == 0
    with pytest.raises(ValueError):
        IdentityCache(0)


def test_an_equal_new_array_is_never_a_hit():
    # the entry holds its objects: an id is not reused while its entry lives (a cache of bare
    # ids would hand "first" to a new array that got the dead one's address)
    c = IdentityCache(4)
    c.get((np.arange(4),), lambda: "first")
    for _ in range(50):
        x = np.arange(4)
        assert c.get((x,), lambda: "fresh") == "fresh"


def test_clear_all_empties_every_cache():
    from pfmap_jax.memo import clear_all

    one, two = IdentityCache(2), IdentityCache(3)
    a = np.zeros(2)
    one.get((a,), lambda: 1)
    two.get((a,), lambda: 2)
    clear_all()
    assert len(one) == 0 and len(two) == 0
    assert two.get((a,), lambda: "made again") == "made again"
