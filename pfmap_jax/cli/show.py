"""``pfmap show``: draw one test sample's map terms and predictions (figure 5) for pfmap or
pfmap_plus (``--method``), or with ``--samples K`` a method's K sampled futures and their
density over the final map."""
from __future__ import annotations

import click

from pfmap_jax.data.readers import SCENES
from pfmap_jax.data.windows import WindowConfig, scene_batch
from pfmap_jax.errors import DataError
from pfmap_jax.methods import Context, available, make
from pfmap_jax.methods.base import check_count
from pfmap_jax.types import to_local
from pfmap_jax.methods.pfmap import model_from_context
from pfmap_jax.methods.plus import plus_model

MAP_MODELS = ("pfmap", "pfmap_plus")  # the methods whose map ``plot_sample`` draws


@click.command("show")
@click.option("--scene", required=True, type=click.Choice(list(SCENES)), help="leave-one-out test scene")
@click.option("--sample", "sample", required=True, type=int, help="index into the scene's test samples")
@click.option("--horizon", type=click.Choice(["8", "12"]), default="12", show_default=True)
@click.option("--baselines", default="linear,cvm,simk", show_default=True,
              help="comma list of methods drawn on the final panel ('' for none)")
@click.option("--params", type=click.Path(dir_okay=False), default=None, help="tuned weights (JSON from `pfmap tune`)")
@click.option("--samples", "samples", default=None, metavar="K",
              help="draw K sampled futures of --method and their density over the final map instead")
@click.option("--method", "method", default="pfmap", show_default=True,
              help="the map model drawn (pfmap or pfmap_plus), or with --samples the method sampled")
@click.option("--seed", default="0", show_default=True, help="seed of the samples")
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="PNG file to write")
def command(scene, sample, horizon, baselines, params, samples, method, seed, out):
    """Draw sample SAMPLE of SCENE's test set: map terms, final map, path, truth, baselines of
    --method's map (pfmap or pfmap_plus), or with --samples K, K samples of --method and their
    KDE density over the final map."""
    # matplotlib only for the command that draws: at the top it would add 0.8 s to every
    # `pfmap` start-up (measured, see cli/__init__.py)
    from pfmap_jax.harness.plots import plot_sample

    window = WindowConfig(pred_len=int(horizon))
    batch = scene_batch(scene, "test", window)
    if not 0 <= sample < batch.size:  # checked before the (slow) model is built
        raise click.BadParameter(f"{sample} is out of range: {scene} has test samples 0..{batch.size - 1}",
                                 param_hint="'--sample'")
    if samples is not None:  # checked before the (slow) model is built: one line, exit status 2
        k, seed = check_count(samples, "--samples"), check_count(seed, "--seed", least=0)
        if method not in available():
            raise DataError(f"unknown method {method!r}; choose from {', '.join(sorted(available()))}")
        ctx = Context(window=window, scene=scene, params=params if method.startswith("pfmap") else None)
        predictor = make(method, ctx)
        if not predictor.can_sample:
            raise DataError(f"--method {method} is deterministic ({predictor.sampler_note}); it draws no samples")
        from pfmap_jax.harness.plots import plot_samples

        one = batch.take([sample])
        drawn = predictor.sample(one, k, seed=seed)  # [1, K, p, 2] world
        local = to_local(drawn.reshape(1, -1, 2), one.origin, one.rotation).reshape(drawn.shape[1:])
        plot_samples(batch, sample, model_from_context(Context(window=window, scene=scene, params=params)), local,
                     method, out)
        click.echo(f"wrote {out}")
        return
    if method not in MAP_MODELS:
        raise click.BadParameter(f"{method!r} has no map to draw; choose from {', '.join(MAP_MODELS)} (or sample "
                                 f"another method with --samples K)", param_hint="'--method'")
    names = [b.strip() for b in baselines.split(",") if b.strip()]
    known = available()
    bad = [b for b in names if b not in known or b in MAP_MODELS]  # the map models draw their own panels
    if bad:
        raise click.BadParameter(f"unknown baseline {', '.join(bad)}; choose from "
                                 f"{', '.join(sorted(set(known) - set(MAP_MODELS)))}", param_hint="'--baselines'")
    ctx = Context(window=window, scene=scene, params=params)
    model = plus_model(ctx) if method == "pfmap_plus" else model_from_context(ctx)
    predictors = {name: make(name, ctx) for name in names}
    plot_sample(batch, sample, model, predictors, out)
    click.echo(f"wrote {out}")
