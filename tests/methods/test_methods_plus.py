"""The methods ``pfmap_plus`` and ``kinematic`` (methods/plus.py): their parameter tables are
what experiments/select_motion.py wrote, the scene picks the row (no scene: POOLED), the
kinematic baseline by hand, options checked with one-line errors, overrides and parameter
files reach the model, the map terms move the end point, and the validation data a scene's
values were chosen on holds none of its test sequences."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pfmap_jax import methods
from pfmap_jax.models import plus as mm
from pfmap_jax.data.readers import SCENES, file_stem, split_files
from pfmap_jax.data.windows import WindowConfig, scene_batch
from pfmap_jax.errors import DataError
from pfmap_jax.harness.evaluate import world_future
from pfmap_jax.harness.metrics import summarize
from pfmap_jax.methods import plus
from pfmap_jax.methods.velocity_table import velocity_defaults
from pfmap_jax.types import to_local

SELECTION = Path(__file__).resolve().parents[2] / "results" / "motion_selection.csv"
W8 = WindowConfig(pred_len=8)
# results/motion_selection.csv was made with the last displacement as the velocity (the default
# then; --set velocity=last now): its recorded figures are reproduced with it
SELECTED_WITH = (("velocity", "last"),)


@pytest.fixture(scope="module")
def hotel():
    """hotel's validation split (biwi_eth with its obstacles among it), every 60th sample."""
    b = scene_batch("hotel", "val", W8)
    return b.take(np.arange(0, b.size, 60))


def _opts(row: dict) -> tuple:
    return tuple((k, repr(float(v))) for k, v in row.items())


def test_tables_are_the_selection_experiments_output():
    df = pd.read_csv(SELECTION, dtype={"scene": str})
    for method, table, pooled in (("pfmap_plus", plus.PLUS_LOSO, plus.PLUS_POOLED),
                                  ("kinematic", plus.KINEMATIC_LOSO, plus.KINEMATIC_POOLED)):
        got = df[df.method == method].set_index("scene")
        assert sorted(got.index) == sorted([*SCENES, "POOLED"])
        for scene, row in [*table.items(), ("POOLED", pooled)]:
            assert set(row) <= set(got.columns), (method, scene)
            for k, v in row.items():
                assert float(got.loc[scene, k]) == v, (method, scene, k)


def test_the_scene_picks_its_row_and_no_scene_the_pooled_one():
    assert plus.table_row(plus.PLUS_LOSO, plus.PLUS_POOLED, "univ") == plus.PLUS_LOSO["univ"]
    assert plus.table_row(plus.PLUS_LOSO, plus.PLUS_POOLED, None) == plus.PLUS_POOLED
    with pytest.raises(DataError, match="no selected parameters"):
        plus.table_row(plus.PLUS_LOSO, plus.PLUS_POOLED, "grand_central")


def _selection_script():
    """experiments/select_motion.py as a module (its stride, horizon, grids and objective)."""
    import importlib.util

    path = Path(__file__).resolve().parents[2] / "experiments" / "select_motion.py"
    spec = importlib.util.spec_from_file_location("select_motion", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _ade_fde(sel, method, scene, part, values):
    """ADE, FDE of ``method`` with ``values`` on the selection's subsample of a split."""
    window = WindowConfig(pred_len=sel.HORIZON)
    b = scene_batch(scene, part, window)
    b = b.take(np.arange(0, b.size, sel.STRIDE))
    opts = tuple((k, repr(float(v))) for k, v in values.items()) + SELECTED_WITH
    if method == "pfmap_plus":
        opts += (("w_goal", repr(sel.W_GOAL)),)
    m = summarize(methods.make(method, methods.Context(window=window, scene=scene, options=opts))(b), world_future(b))
    return m["ade"], m["fde"]


def test_values_chosen_for_a_scene_never_saw_its_test_sequences():
    """select_motion chooses scene S's row on ``scene_batch(S, "val")``: those files belong to
    other sequences than S's test files, and the table is that choice. Rerun for kinematic on
    univ (the smallest split): the grid's best on univ's validation subsample is the table's
    row and reproduces the recorded val ADE/FDE, which univ's test split does not."""
    for scene in SCENES:
        val = {file_stem(p) for p in split_files(scene, "val")}
        test = {file_stem(p) for p in split_files(scene, "test")}
        assert val and test and not val & test, scene
    sel = _selection_script()
    df = pd.read_csv(SELECTION, dtype={"scene": str}).set_index(["method", "scene"])
    scores = {tuple(v.items()): _ade_fde(sel, "kinematic", "univ", "val", v) for v in sel.grid(sel.KIN_GRID)}
    best = dict(min(scores, key=lambda v: sum(scores[v])))
    assert best == plus.KINEMATIC_LOSO["univ"]
    rec = df.loc[("kinematic", "univ")]
    assert scores[tuple(best.items())] == pytest.approx((rec.val_ade, rec.val_fde), rel=1e-9)
    on_test = _ade_fde(sel, "kinematic", "univ", "test", best)
    assert abs(on_test[0] - rec.val_ade) > 0.01


def test_no_scene_predicts_with_the_pooled_values(hotel):
    """Context(scene=None) == a scene's context with the POOLED values set as options (the
    model reads no database, so the scene only chooses the row)."""
    for name, pooled in (("pfmap_plus", plus.PLUS_POOLED), ("kinematic", plus.KINEMATIC_POOLED)):
        a = methods.make(name, methods.Context(window=W8))(hotel)
        opts = _opts(pooled) + velocity_defaults(None)  # the pooled velocity row too
        b = methods.make(name, methods.Context(window=W8, scene="zara2", options=opts))(hotel)
        np.testing.assert_array_equal(a, b)


def test_kinematic_by_hand():
    """A straight track at 0.3 m/step (r = 1, so kappa does not matter): step j is
    0.3 (1 - decel j) further along the heading, here in the world frame."""
    b = scene_batch("zara1", "val", W8).take([0])
    theta, x0 = 0.7, np.array([3.0, -2.0])
    head = np.array([np.cos(theta), np.sin(theta)])
    world_obs = x0 + 0.3 * np.arange(-7, 1)[:, None] * head
    rot = np.array([[[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]]])
    b = b._replace(obs=to_local(world_obs[None], x0[None], rot), origin=x0[None], rotation=rot)
    decel = 0.01
    want = x0 + np.cumsum(0.3 * (1 - decel * np.arange(1, 9)))[:, None] * head
    for kappa in (0.5, 3.0):
        got = methods.make("kinematic", methods.Context(
            window=W8, scene="eth", options=(("decel", str(decel)), ("kappa", str(kappa)))))(b)
        np.testing.assert_allclose(got[0], want, atol=2e-6)


def test_bad_options_are_one_line_errors(hotel):
    bad = [("terms_off", "bogus"), ("goal", "soft"), ("extend", "bounce"), ("grid_scaling", "maybe"),
           ("decel", "-1"), ("kappa", "nan"), ("social_sx", "0"), ("w_goal", "x"), ("workers", "0"),
           ("neighbour_region", "behind")]
    for key, value in bad:
        with pytest.raises(DataError) as err:
            methods.make("pfmap_plus", methods.Context(window=W8, scene="hotel", options=((key, value),)))(hotel)
        assert "\n" not in str(err.value), key
    with pytest.raises(DataError):
        methods.make("kinematic", methods.Context(window=W8, scene="hotel", options=(("decel", "inf"),)))


def test_overrides_and_parameter_files_reach_the_model(hotel, tmp_path):
    row = plus.PLUS_LOSO["hotel"]
    ctx = methods.Context(window=W8, scene="hotel")
    base = methods.make("pfmap_plus", ctx)(hotel)
    same = methods.make("pfmap_plus", methods.Context(window=W8, scene="hotel", options=_opts(row)))(hotel)
    np.testing.assert_array_equal(base, same)
    slower = methods.make("pfmap_plus", methods.Context(window=W8, scene="hotel", options=(("decel", "0.05"),)))(hotel)
    assert np.abs(slower - base).max() > 0.05
    path = tmp_path / "p.json"
    mm.params_to_json(mm.motion_params(**row), path)
    # the file replaces the continuous values; the velocity estimator stays the scene's option
    from_file = methods.make("pfmap_plus", methods.Context(window=W8, scene="eth", params=str(path),
                                                           options=velocity_defaults("hotel")))(hotel)
    np.testing.assert_array_equal(from_file, base)
    path.write_text('{"decel": 0.01}')
    with pytest.raises(DataError, match="bad motion parameter file"):
        methods.make("pfmap_plus", methods.Context(window=W8, scene="eth", params=str(path)))
    with pytest.raises(DataError, match="no such parameter file"):
        methods.make("pfmap_plus", methods.Context(window=W8, scene="eth", params=str(tmp_path / "none.json")))


def test_the_map_terms_move_the_end_point(hotel):
    """pfmap_plus is a map model: switching its map terms off moves final positions, and
    the diagnostics count every query."""
    on = methods.make("pfmap_plus", methods.Context(window=W8, scene="hotel")).predict(hotel)
    off = methods.make("pfmap_plus", methods.Context(window=W8, scene="hotel", options=(
        ("terms_off", "neighbours,candidates,linearity,speed,min_distance,obstacles"),))).predict(hotel)
    moved = np.linalg.norm(on.world[:, -1] - off.world[:, -1], axis=-1)
    assert (moved > 0.01).sum() >= 3, np.sort(moved)[-5:]
    assert on.diagnostics.n == hotel.size and on.diagnostics.nonfinite_fallback == 0
    assert np.isfinite(on.world).all() and np.isfinite(off.world).all()
