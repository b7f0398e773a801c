"""Hypothesis strategies shared by the tests of the path stage (and any test of a grid map):
small grids of signed weights with blocked cells, start and target cells.

A few fixed small shapes, so that hypothesis does not compile the jitted kernels afresh for
every example."""
from __future__ import annotations

import hypothesis.extra.numpy as hnp
import numpy as np
from hypothesis import strategies as st

SMALL_SHAPES = [(3, 4), (5, 5), (6, 3), (7, 6)]


def weights(h: int, w: int):
    """Map weights [h, w] float32 in [-50, 100] (the cost of a cell is a decreasing function)."""
    return hnp.arrays(np.float32, (h, w), elements=st.floats(-50, 100, width=32))


@st.composite
def passable(draw, h: int, w: int, fractions=(0.0, 0.2, 0.4, 0.6)):
    """[h, w] bool, True where a cell can be entered: each cell blocked with a probability drawn
    from ``fractions`` (0: none blocked)."""
    fraction = draw(st.sampled_from(list(fractions)))
    return ~(draw(hnp.arrays(np.float64, (h, w), elements=st.floats(0, 1))) < fraction)


def cell(h: int, w: int):
    """A cell (i, j) of an [h, w] grid."""
    return st.tuples(st.integers(0, h - 1), st.integers(0, w - 1))


@st.composite
def grids(draw):
    """(weights [h, w], passable [h, w], start (i, j), target (i, j), cost scale) of one grid."""
    h, w = draw(st.sampled_from(SMALL_SHAPES))
    return (draw(weights(h, w)), draw(passable(h, w)), draw(cell(h, w)), draw(cell(h, w)),
            draw(st.sampled_from([0.3, 1.0, 4.0])))
