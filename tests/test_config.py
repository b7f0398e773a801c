"""Every string option of every configuration is checked when it is made: a one-line
DataError (a ValueError) naming the option, never a silently different run."""
from __future__ import annotations

import pytest

from pfmap_jax import methods
from pfmap_jax.data.windows import PROTOCOLS, WindowConfig
from pfmap_jax.errors import DataError
from pfmap_jax.matching.index import MATCH_MODES
from pfmap_jax.matching.similarity import DescriptorConfig
from pfmap_jax.models.pfmap import PATH_SMOOTHINGS, ModelConfig
from pfmap_jax.params import ALL_TERMS, DCS_RULES, NEIGHBOUR_REGIONS, MapConfig
from pfmap_jax.tune import TuneConfig
from pfmap_jax.tune.batches import EXCLUDE_RULES

BAD = [
    (ModelConfig, {"path_smoothing": "shortcutt"}, "path_smoothing"),
    (ModelConfig, {"match_mode": "exactt"}, "match_mode"),
    (ModelConfig, {"chunk": 0}, "chunk"),
    (MapConfig, {"neighbour_region": "ahead"}, "neighbour_region"),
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
    """Each allowed value of each string option makes a configuration that holds that value
    (a check that silently swapped a value for another would fail here)."""
    choices = [
        (ModelConfig, "match_mode", MATCH_MODES), (ModelConfig, "path_smoothing", PATH_SMOOTHINGS),
        (MapConfig, "dcs_rule", DCS_RULES),
        (MapConfig, "neighbour_region", NEIGHBOUR_REGIONS), (WindowConfig, "protocol", tuple(PROTOCOLS)),
        (TuneConfig, "exclude", EXCLUDE_RULES),
    ]
    for cls, field, allowed in choices:
        assert getattr(cls(), field) in allowed, (cls.__name__, field)  # the default is one of them
        assert len(allowed) >= 2, (cls.__name__, field)
        for value in allowed:
            assert getattr(cls(**{field: value}), field) == value, (cls.__name__, field, value)
    for term in ALL_TERMS:
        assert MapConfig(terms={term}).terms == {term}
    assert MapConfig().terms == ALL_TERMS
    both = ModelConfig(path_smoothing="none", match_mode="exact")
    assert (both.path_smoothing, both.match_mode) == ("none", "exact")


@pytest.mark.parametrize("name, option", [("sim1", ("match", "fastt")), ("simk", ("weights", "inverted")),
                                          ("pfmap", ("smoothing", "shortcutt")), ("pfmap", ("dcs_rule", "recentt"))])
def test_method_options_are_checked_when_the_method_is_made(name, option):
    ctx = methods.Context(window=WindowConfig(pred_len=8), scene="hotel", options=(option,))
    with pytest.raises(DataError, match=option[1]):
        methods.make(name, ctx)
