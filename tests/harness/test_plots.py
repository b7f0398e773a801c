"""Figures: plot_sample writes the PNG it should and draws what the model computed; the
``show`` command fails cleanly on a bad index. Agg backend, a small database for speed."""
import matplotlib

matplotlib.use("Agg")

import matplotlib.image as mpimg  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from click.testing import CliRunner  # noqa: E402

from pfmap_jax import methods as m  # noqa: E402
from pfmap_jax.cli import cli, main  # noqa: E402
from pfmap_jax.data.database import from_batch  # noqa: E402
from pfmap_jax.data.windows import WindowConfig, scene_batch  # noqa: E402
from pfmap_jax.harness import plots  # noqa: E402
from pfmap_jax.matching.candidates import matcher_for  # noqa: E402
from pfmap_jax.models.pfmap import PFMap  # noqa: E402
from pfmap_jax.types import to_local  # noqa: E402

WINDOW = WindowConfig(pred_len=12)


@pytest.fixture(scope="module")
def drawn(tmp_path_factory):
    """Sample 40 of eth's test set drawn with a model whose database is hotel's test set
    (any real database will do for a drawing check, and this one builds in seconds)."""
    batch = scene_batch("eth", "test", WINDOW)
    db = from_batch(scene_batch("hotel", "test", WINDOW))
    model = PFMap(db, matcher_for(db))
    ctx = m.Context(window=WINDOW, scene="eth")
    preds = {name: m.make(name, ctx) for name in ("linear", "cvm")}
    out = tmp_path_factory.mktemp("plots") / "sample.png"
    s, fig = plots.plot_sample(batch, 40, model, preds, out, dpi=40, close=False)
    yield batch, model, s, fig, out
    matplotlib.pyplot.close(fig)


def test_plot_sample_writes_png_of_expected_size(drawn):
    _, _, s, _, out = drawn
    assert out.is_file() and out.stat().st_size > 10_000
    img = mpimg.imread(out)
    assert img.shape[:2] == s["size_px"]
    assert img.shape[1] == round(19.5 * 40)  # the figure is 19.5 in wide
    assert img[..., :3].std() > 0.05  # not a blank canvas


def test_heat_maps_cover_the_grid_in_metres_and_show_the_weights(drawn):
    _, model, s, fig, _ = drawn
    grid = model.cfg.map.grid
    heats = [im for ax in fig.axes for im in ax.get_images() if im.get_gid() == "heat"]
    assert len(heats) == 7  # obstacles, five terms, final map
    for im in heats:
        np.testing.assert_allclose(im.get_extent(), [0.0, 7.0, -1.8, 1.8], atol=1e-9)
        assert im.get_array().shape == (grid.cols, grid.rows)  # x along the heading is horizontal
    np.testing.assert_allclose(np.asarray(heats[-1].get_array()), s["weights"].T)


def test_plotted_paths_are_the_prediction_and_the_truth(drawn):
    batch, model, s, fig, _ = drawn
    lines = {ln.get_gid(): ln for ax in fig.axes for ln in ax.get_lines() if ln.get_gid()}
    path = np.asarray(lines["pfmap_path"].get_xydata())
    np.testing.assert_allclose(path[0], [0.0, 0.0])  # starts at the agent (frame origin)
    np.testing.assert_allclose(path[1:], s["pfmap"], atol=1e-6)
    # the path drawn is the model's own prediction of that sample (its predict route, not the
    # plot's), and it reaches the drawn destination
    want = model.predict_local(batch.take([40]))[0]
    np.testing.assert_allclose(path[1:], want, atol=1e-5)
    assert s["reached"]
    np.testing.assert_allclose(s["pfmap"][-1], s["dest"], atol=1e-4)
    labels = {ln.get_label(): ln for ax in fig.axes for ln in ax.get_lines()}
    np.testing.assert_allclose(labels["ground truth"].get_xydata()[1:], batch.fut[40], atol=1e-9)
    cvm = next(ln for lb, ln in labels.items() if lb.startswith("cvm"))
    v = batch.obs[40, -1] - batch.obs[40, -2]
    np.testing.assert_allclose(cvm.get_xydata()[-1], v * 12, atol=1e-4)


def test_show_rejects_out_of_range_sample_without_traceback(tmp_path, capsys):
    out = tmp_path / "x.png"
    res = CliRunner().invoke(cli, ["show", "--scene", "eth", "--sample", "100000", "--out", str(out)])
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output and "out of range" in res.output
    with pytest.raises(SystemExit) as exc:  # the installed entry point
        main(["show", "--scene", "eth", "--sample", "-1", "--out", str(out)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and "0..180" in err
    assert not out.exists()


@pytest.fixture(scope="module")
def drawn_plus(tmp_path_factory):
    """Sample 0 of eth's test set drawn for pfmap_plus (``MotionModel``): its grid is scaled
    for that agent (1.26 x metres per cell), so an unscaled drawing would misplace the map."""
    from pfmap_jax.methods.plus import plus_model

    batch = scene_batch("eth", "test", WINDOW)
    ctx = m.Context(window=WINDOW, scene="eth")
    model = plus_model(ctx)
    out = tmp_path_factory.mktemp("plots") / "plus.png"
    s, fig = plots.plot_sample(batch, 0, model, {"cvm": m.make("cvm", ctx)}, out, dpi=40, close=False)
    yield batch, ctx, model, s, fig, out
    matplotlib.pyplot.close(fig)


def test_plus_maps_are_drawn_on_the_agents_scaled_grid(drawn_plus):
    _, _, model, s, fig, out = drawn_plus
    assert out.is_file() and s["method"] == "pfmap_plus"
    assert s["scale"] > 1.1  # the case this test is about
    g, k = model.cfg.map.grid, s["scale"]
    want = [g.x_min * k, (g.x_min + g.rows * g.cell) * k, g.y_min * k, -g.y_min * k]
    heats = [im for ax in fig.axes for im in ax.get_images() if im.get_gid() in ("heat", "goal")]
    assert len(heats) == 7 and sum(im.get_gid() == "goal" for im in heats) == 1
    for im in heats:
        np.testing.assert_allclose(im.get_extent(), want, atol=1e-6)
        assert im.get_array().shape == (g.cols, g.rows)
    np.testing.assert_allclose(np.asarray(heats[-1].get_array()), s["weights"].T)
    goal = next(im for im in heats if im.get_gid() == "goal").get_array()
    assert np.ma.getmaskarray(goal).T.tolist() == (~s["passable"]).tolist()  # +inf (impassable) masked


def test_plus_path_drawn_is_the_methods_prediction(drawn_plus):
    batch, ctx, _, s, fig, _ = drawn_plus
    lines = {ln.get_gid(): ln for ax in fig.axes for ln in ax.get_lines() if ln.get_gid()}
    one = batch.take([0])
    want = to_local(np.asarray(m.make("pfmap_plus", ctx)(one), np.float64), one.origin, one.rotation)[0]
    np.testing.assert_allclose(lines["pfmap_plus_path"].get_xydata()[1:], want, atol=1e-5)
    path = lines["pfmap_plus_map_path"].get_xydata()
    np.testing.assert_allclose(path[0], [0.0, 0.0], atol=1e-6)  # the map path starts at the agent
    assert "pfmap_path" not in lines


def test_show_draws_pfmap_plus_and_refuses_a_method_without_a_map(tmp_path):
    out = tmp_path / "plus.png"
    res = CliRunner().invoke(cli, ["show", "--scene", "eth", "--sample", "0", "--method", "pfmap_plus",
                                   "--baselines", "cvm", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert out.is_file() and mpimg.imread(out)[..., :3].std() > 0.05
    bad = tmp_path / "cvm.png"
    res = CliRunner().invoke(cli, ["show", "--scene", "eth", "--sample", "0", "--method", "cvm", "--out", str(bad)])
    assert res.exit_code == 2 and "no map to draw" in res.output and "Traceback" not in res.output
    assert not bad.exists()
    res = CliRunner().invoke(cli, ["show", "--scene", "eth", "--sample", "0", "--method", "pfmap_plus",
                                   "--baselines", "pfmap", "--out", str(bad)])
    assert res.exit_code == 2 and "unknown baseline pfmap" in res.output
