"""methods.options: every --set key declared once, checked, and handed to the methods that read it."""
from __future__ import annotations

import math

import pytest

from pfmap_jax import methods
from pfmap_jax.data.windows import WindowConfig
from pfmap_jax.errors import DataError
from pfmap_jax.methods import options as O
from pfmap_jax.methods.pfmap import PLUS_OPTIONS
from pfmap_jax.methods.plus import PLUS_DEFAULTS
from pfmap_jax.methods.velocity_table import VELOCITY_KEYS
from pfmap_jax.models.pfmap import ModelConfig
from pfmap_jax.params import MapConfig

# the settings of the configurations the options feed, written out here (not read from the table)
CONFIG_DEFAULTS = {
    "n_candidates": MapConfig().n_candidates, "normalise_destination": MapConfig().normalise_destination,
    "dcs_rule": MapConfig().dcs_rule, "dcs_steps": MapConfig().dcs_steps,
    "match": ModelConfig().match_mode, "speed_match": ModelConfig().cand_speed_match,
    "smoothing": ModelConfig().path_smoothing, "residual": ModelConfig().cand_residual,
    "cost_temperature": ModelConfig().cost_temperature,
}


def test_every_key_declared_once_with_help_and_methods():
    keys = [o.key for o in O.OPTIONS]
    assert len(keys) == len(set(keys))
    for o in O.OPTIONS:
        assert o.kind in O.KINDS and o.help and "\n" not in o.help
        assert o.methods and set(o.methods) <= set(methods.available()), o.key
    assert O.keys_of("linear") == ()
    assert set(O.keys_of("cvm")) == {"noise", "sigma_heading", "sigma_speed"}  # its sampler only
    assert set(O.keys_of("cvm")) < set(O.keys_of("pfmap"))
    assert {k for k, _ in PLUS_OPTIONS} <= set(O.keys_of("pfmap"))  # the former pfmap_plus is pfmap + these
    assert set(O.keys_of("kinematic")) == {"decel", "kappa", *VELOCITY_KEYS} < set(O.keys_of("pfmap_plus"))
    assert {k for k, _ in PLUS_DEFAULTS} <= set(O.keys_of("pfmap_plus"))
    assert {"k", "weights", "eps", "temperature"} <= set(O.keys_of("simk")) - set(O.keys_of("sim1"))


def test_defaults_are_the_configs():
    for key, value in CONFIG_DEFAULTS.items():
        assert O.BY_KEY[key].default == value, key
    assert O.resolve("pfmap")["terms_off"] == frozenset()
    assert all(O.BY_KEY[k].key in O.keys_of("pfmap") for k, _ in PLUS_OPTIONS)


@pytest.mark.parametrize("key, text, value", [
    ("n_candidates", "5", 5), ("n_candidates", "1", 1), ("match", "exact", "exact"),
    ("normalise_destination", "0", False), ("normalise_destination", "true", True),
    ("terms_off", "linearity,speed", frozenset({"linearity", "speed"})), ("terms_off", "", frozenset()),
    ("dest_w", "0.3,0.15,0.8", (0.3, 0.15, 0.8)), ("cand_scale", "0", 0.0), ("workers", "2", 2),
    ("cost_temperature", "2.5", 2.5),
])
def test_good_values_parse(key, text, value):
    assert O.resolve("pfmap", [(key, text)])[key] == value


def test_delta_may_be_infinite():
    assert math.isinf(O.resolve("sim1", [("delta", "inf")])["delta"])


@pytest.mark.parametrize("method, key, text, words", [
    ("pfmap", "n_candidates", "abc", "expected integer in 1..5"),
    ("pfmap", "n_candidates", "0", "expected integer in 1..5"),
    ("pfmap", "n_candidates", "6", "expected integer in 1..5"),
    ("pfmap", "n_candidates", "2.5", "expected integer"),
    ("pfmap", "cost_temperature", "0", "number > 0"),
    ("pfmap", "cost_temperature", "nan", "number > 0"),
    ("pfmap", "cand_scale", "-1", "number >= 0"),
    ("pfmap", "match", "fastt", "fast | exact"),
    ("pfmap", "speed_match", "maybe", "1 or 0"),
    ("pfmap", "terms_off", "speeed", "unknown map term"),
    ("pfmap", "dest_w", "1", "2 to 6 comma-separated numbers"),
    ("pfmap", "dest_w", "1,x", "2 to 6 comma-separated numbers"),
    ("pfmap", "terms_of", "speed", "did you mean terms_off"),
    ("pfmap", "k", "3", "not used by pfmap; it is read by simk"),
    ("cvm", "match", "exact", "not used by cvm"),
    ("simk", "eps", "0", "number > 0"),
    ("sim1", "delta", "-inf", "number > 0"),
])
def test_bad_values_are_one_line_errors(method, key, text, words):
    with pytest.raises(DataError, match=words) as info:
        O.resolve(method, [(key, text)])
    assert "\n" not in str(info.value)


def test_later_pairs_win():
    assert O.resolve("pfmap", [("n_candidates", "2"), ("n_candidates", "4")])["n_candidates"] == 4


def test_split_hands_each_method_its_own_keys():
    got = O.split(["cvm", "sim1", "simk", "pfmap"], [("match", "exact"), ("k", "5")])
    assert got == {"cvm": (), "sim1": (("match", "exact"),), "simk": (("match", "exact"), ("k", "5")),
                   "pfmap": (("match", "exact"),)}
    with pytest.raises(DataError, match="used by none of the chosen methods"):
        O.split(["cvm", "pfmap"], [("k", "5")])
    with pytest.raises(DataError, match="expected integer"):
        O.split(["simk"], [("k", "five")])


def test_make_checks_before_building():
    ctx = methods.Context(window=WindowConfig(pred_len=8), scene="hotel", options=(("n_candidates", "abc"),))
    with pytest.raises(DataError, match="n_candidates=abc"):
        methods.make("pfmap", ctx)
    with pytest.raises(DataError, match="not used by cvm"):
        methods.make("cvm", methods.Context(window=WindowConfig(), options=(("k", "3"),)))


def test_describe_lists_every_key():
    text = O.describe({"pfmap_plus": dict(PLUS_DEFAULTS)})
    for o in O.OPTIONS:
        assert f"\n{o.key} " in "\n" + text, o.key
    assert "default none (pfmap_plus: shortcut)" in text
