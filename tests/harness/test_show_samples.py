"""``pfmap show --samples K`` (issue 12): the samples figure is written and draws what was
sampled, its density is the per-step KDE (against scipy), and bad counts or a
deterministic method are one-line errors with exit status 2, before anything is built."""
import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from scipy.stats import gaussian_kde  # noqa: E402

from pfmap_jax import methods as m  # noqa: E402
from pfmap_jax.cli import main  # noqa: E402
from pfmap_jax.data.database import from_batch  # noqa: E402
from pfmap_jax.data.windows import WindowConfig, scene_batch  # noqa: E402
from pfmap_jax.harness import plots  # noqa: E402
from pfmap_jax.harness.distribution import kde_density  # noqa: E402
from pfmap_jax.matching.candidates import matcher_for  # noqa: E402
from pfmap_jax.models.pfmap import PFMap  # noqa: E402
from pfmap_jax.types import to_local  # noqa: E402

WINDOW = WindowConfig(pred_len=12)


def test_kde_density_is_the_mean_of_scipys_per_step_kdes():
    rng = np.random.default_rng(0)
    samples = rng.normal(size=(9, 4, 2)) * [0.5, 0.2] + np.arange(4)[None, :, None]
    x = rng.normal(size=(30, 2)) * 1.5 + 1.5
    want = np.mean([gaussian_kde(samples[:, t].T)(x.T) for t in range(4)], axis=0)
    np.testing.assert_allclose(np.asarray(kde_density(samples, x)), want, rtol=2e-4, atol=1e-9)
    standing = np.zeros((5, 3, 2))  # degenerate: the documented jitter, never NaN
    assert np.isfinite(np.asarray(kde_density(standing, x))).all()


@pytest.mark.slow
def test_plot_samples_draws_the_samples_and_their_density(tmp_path):
    batch = scene_batch("eth", "test", WINDOW)
    db = from_batch(scene_batch("hotel", "test", WINDOW))  # a small real database builds fast
    model = PFMap(db, matcher_for(db))
    one = batch.take([40])
    drawn = m.make("cvm", m.Context(window=WINDOW, scene="eth")).sample(one, 7, seed=1)
    local = to_local(drawn.reshape(1, -1, 2), one.origin, one.rotation).reshape(7, 12, 2)
    out = tmp_path / "samples.png"
    s, fig = plots.plot_samples(batch, 40, model, local, "cvm", out, dpi=40, close=False)
    try:
        assert out.is_file() and out.stat().st_size > 5_000
        lines = {ln.get_gid(): ln for ax in fig.axes for ln in ax.get_lines() if ln.get_gid()}
        for j in range(7):
            np.testing.assert_allclose(np.asarray(lines[f"sample{j}"].get_xydata())[1:], local[j])
        xs, ys = s["mesh"]
        mass = s["density"].sum() * (xs[1] - xs[0]) * (ys[1] - ys[0])
        assert 0.8 < mass < 1.05  # the view holds the samples: nearly all the density
        dens = [im for ax in fig.axes for im in ax.get_images() if im.get_gid() == "density"]
        assert len(dens) == 1
    finally:
        matplotlib.pyplot.close(fig)


@pytest.mark.parametrize("args", [["--samples", "0"], ["--samples", "-3"], ["--samples", "1.5"], ["--samples", "x"],
                                  ["--samples", "3", "--seed", "-1"], ["--samples", "3", "--method", "linear"],
                                  ["--samples", "3", "--method", "nope"]])
def test_show_bad_samples_exit_2_with_one_line(args, capsys, tmp_path):
    out = tmp_path / "x.png"
    with pytest.raises(SystemExit) as code:
        main(["show", "--scene", "eth", "--sample", "40", "--out", str(out), *args])
    assert code.value.code == 2
    err = capsys.readouterr().err
    assert err.strip().count("\n") == 0 and err.startswith("error:")
    assert not out.exists()


@pytest.mark.slow
def test_show_samples_writes_the_figure(tmp_path, capsys):
    out = tmp_path / "s.png"
    with pytest.raises(SystemExit) as code:
        main(["show", "--scene", "eth", "--sample", "40", "--samples", "5", "--method", "cvm", "--out", str(out)])
    assert code.value.code == 0 and out.is_file() and out.stat().st_size > 10_000
    assert "wrote" in capsys.readouterr().out
