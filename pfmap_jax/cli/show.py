"""``pfmap show``: draw one test sample's map terms and predictions (figure 5)."""
from __future__ import annotations

import click

from pfmap_jax.data.readers import SCENES
from pfmap_jax.data.windows import WindowConfig, scene_batch
from pfmap_jax.methods import Context, available, make
from pfmap_jax.methods.pfmap import model_from_context


@click.command("show")
@click.option("--scene", required=True, type=click.Choice(list(SCENES)), help="leave-one-out test scene")
@click.option("--sample", "sample", required=True, type=int, help="index into the scene's test samples")
@click.option("--horizon", type=click.Choice(["8", "12"]), default="12", show_default=True)
@click.option("--baselines", default="linear,cvm,simk", show_default=True,
              help="comma list of methods drawn on the final panel ('' for none)")
@click.option("--params", type=click.Path(dir_okay=False), default=None, help="tuned weights (JSON from `pfmap tune`)")
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="PNG file to write")
def command(scene, sample, horizon, baselines, params, out):
    """Draw sample SAMPLE of SCENE's test set: map terms, final map, path, truth, baselines."""
    # matplotlib only for the command that draws: at the top it would add 0.8 s to every
    # `pfmap` start-up (measured, see cli/__init__.py)
    from pfmap_jax.harness.plots import plot_sample

    window = WindowConfig(pred_len=int(horizon))
    batch = scene_batch(scene, "test", window)
    if not 0 <= sample < batch.size:  # checked before the (slow) model is built
        raise click.BadParameter(f"{sample} is out of range: {scene} has test samples 0..{batch.size - 1}",
                                 param_hint="'--sample'")
    names = [b.strip() for b in baselines.split(",") if b.strip()]
    known = available()
    bad = [b for b in names if b not in known or b == "pfmap"]
    if bad:
        raise click.BadParameter(f"unknown baseline {', '.join(bad)}; choose from "
                                 f"{', '.join(sorted(set(known) - {'pfmap'}))}", param_hint="'--baselines'")
    ctx = Context(window=window, scene=scene, params=params)
    model = model_from_context(ctx)
    predictors = {name: make(name, ctx) for name in names}
    plot_sample(batch, sample, model, predictors, out)
    click.echo(f"wrote {out}")
