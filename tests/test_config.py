"""Every string option of every configuration is checked when it is made: a one-line
DataError (a ValueError) naming the option, never a silently different run."""
from __future__ import annotations

import pytest

from pfmap_jax import methods
from pfmap_jax.data.windows import WindowConfig
from pfmap_jax.errors import DataError
from pfmap_jax.matching.similarity import DescriptorConfig
from pfmap_jax.models.pfmap import ModelConfig
from pfmap_jax.params import MapConfig
from pfmap_jax.tune import TuneConfig

BAD = [
    (ModelConfig, {"path_smoothing": "shortcutt"}, "path_smoothing"),
    (ModelConfig, {"match_mode": "exactt"}, "match_mode"),
    (ModelConfig, {"chunk": 0}, "chunk"),
    (MapConfig, {"obstacle_rule": "touches"}, "obstacle_rule"),
    (MapConfig, {"linearity_rule": "bands"}, "linearity_rule"),
    (MapConfig, {"dmin_reference": "agents"}, "dmin_reference"),
    (MapConfig, {"dcs_rule": "symetric"}, "dcs_rule"),
    (MapConfig, {"terms": {"speeed"}}, "speeed"),
    (MapConfig, {"n_candidates": 6}, "n_candidates"),
    (WindowConfig, {"protocol": "sgann"}, "protocol"),
    (DescriptorConfig, {"n_neighbours": -1}, "n_neighbours"),
    (DescriptorConfig, {"unit": 0.0}, "unit"),
    (TuneConfig, {"exclude": "files"}, "exclude"),
    (TuneConfig, {"frozen": ("w00",)}, "unknown leaves"),
]


@pytest.mark.parametrize("cls, kwargs, word", BAD, ids=[f"{c.__name__}-{w}" for c, _, w in BAD])
def test_bad_option_is_a_one_line_data_error(cls, kwargs, word):
    with pytest.raises(DataError) as err:
        cls(**kwargs)
    assert isinstance(err.value, ValueError)
    assert word in str(err.value) and "\n" not in str(err.value)


def test_defaults_and_every_allowed_value_are_accepted():
    for smoothing in ("none", "shortcut"):
        for mode in ("fast", "exact"):
            ModelConfig(path_smoothing=smoothing, match_mode=mode)
    MapConfig(obstacle_rule="centre", linearity_rule="cone", dmin_reference="agent", dcs_rule="recent")
    WindowConfig(protocol="single")
    TuneConfig(exclude="structure")


@pytest.mark.parametrize("name, option", [("sim1", ("match", "fastt")), ("simk", ("weights", "inverted")),
                                          ("pfmap", ("smoothing", "shortcutt")), ("pfmap", ("dcs_rule", "recentt"))])
def test_method_options_are_checked_when_the_method_is_made(name, option):
    ctx = methods.Context(window=WindowConfig(pred_len=8), scene="hotel", options=(option,))
    with pytest.raises(DataError, match=option[1]):
        methods.make(name, ctx)
