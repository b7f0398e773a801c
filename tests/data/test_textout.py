"""data.textout: the vectorised number formatting of the writers, against Python's own."""
import numpy as np
import pytest

from pfmap_jax.data import textout


def _lines(cols):
    return textout.join(cols).decode().splitlines()


def test_integers_are_str():
    v = np.array([0, 7, -3, 10, 99, 100, -1000, 123456789012, -(2**62)], np.int64)
    assert _lines([textout.integers(v)]) == [str(int(x)) for x in v]


@pytest.mark.parametrize("decimals", [0, 1, 4, 6])
def test_fixed_matches_printf(decimals):
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.normal(size=2000) * 10.0 ** rng.integers(-3, 5, 2000), [0.0, 1.0, -1.0, 12.5, -0.25]])
    got = _lines([textout.fixed(x, decimals)])
    want = [f"{v:.{decimals}f}" for v in x]
    want = [w[1:] if w.startswith("-") and float(w) == 0 else w for w in want]  # no "-0.0000"
    assert got == want


def test_negative_values_that_round_to_zero_lose_their_sign():
    assert _lines([textout.fixed(np.array([-0.00001, -0.00005001, -0.4]), 4)]) == ["0.0000", "-0.0001", "-0.4000"]


def test_exact_and_number_round_trip():
    rng = np.random.default_rng(1)
    x = rng.normal(size=500) * 1e3
    assert [float(s) for s in _lines([textout.exact(x)])] == list(x)
    assert _lines([textout.number(np.array([1.0, 20.0, -3.0]))]) == ["1", "20", "-3"]
    assert _lines([textout.number(np.array([1.5, 2.0]))]) == ["1.5", "2.0"]


def test_columns_join_into_csv_lines():
    n = 3
    cols = [textout.integers([1, 22, 333]), textout.literal(",", n), textout.fixed(np.array([0.5, -1.25, 3.0]), 2)]
    assert textout.join(cols) == b"1,0.50\n22,-1.25\n333,3.00\n"
