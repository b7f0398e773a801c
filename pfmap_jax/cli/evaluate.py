"""``pfmap evaluate``: score methods on the leave-one-out test sets."""
from __future__ import annotations

from pathlib import Path

import click

from pfmap_jax.cli.common import parse_settings, split_list
from pfmap_jax.data.readers import SCENES
from pfmap_jax.harness.evaluate import compact_table, evaluate, write
from pfmap_jax.methods import available


@click.command("evaluate")
@click.option("--scenes", default="all", show_default=True, help="all, or a comma list of eth,hotel,univ,zara1,zara2")
@click.option("--horizon", type=click.Choice(["8", "12", "8,12"]), default="12", show_default=True)
@click.option("--methods", "methods_", default="linear,cvm,sim1,simk,pfmap,pfmap_plus", show_default=True,
              help="comma list; see `pfmap methods`")
@click.option("--protocol", type=click.Choice(["sgan", "single"]), default="sgan", show_default=True)
@click.option("--params", type=click.Path(dir_okay=False), default=None, help="tuned weights (JSON from `pfmap tune`)")
@click.option("--out", type=click.Path(file_okay=False), default="out", show_default=True)
@click.option("--set", "settings", multiple=True, metavar="KEY=VALUE",
              help="method option, repeatable (e.g. terms_off=linearity, n_candidates=5; `pfmap methods --options` "
                   "lists them); each method receives only the keys it reads, a key no chosen method reads is an error")
@click.option("--quiet", is_flag=True, help="no progress bar")
@click.option("--samples", "samples", default=None, metavar="K",
              help="draw K futures per agent (20 is the field's standard): adds k, min_ade_k, min_fde_k, nll_kde; "
                   "deterministic methods are scored with k = 1")
@click.option("--nll-samples", "nll_samples", default=None, metavar="S", help="samples of the KDE NLL (default K)")
@click.option("--seed", default="0", show_default=True, help="seed of the samples (reproducible)")
@click.option("--per-sample", "per_sample", is_flag=True, help="also write OUT/samples.csv, one row per scored agent")
@click.option("--by-type", "by_type", is_flag=True, help="also a table per TrajNet++ type I-IV (OUT/metrics_by_type.csv)")
@click.option("--memory", type=click.Choice(["auto", "none"]), default="none", show_default=True,
              help="scene memory of pfmap_plus: auto = each test scene's same-site training files (named on stderr "
                   "with their point counts), none = no memory")
def command(scenes, horizon, methods_, protocol, params, out, settings, quiet, samples, nll_samples, seed,
            per_sample, by_type, memory):
    """Score methods on the leave-one-out test sets; prints a method x scene table of ADE/FDE and
    writes the full table (success rates, collisions, best-of-K) to OUT/metrics.csv and metrics.md."""
    scene_list = split_list(scenes, SCENES, "scene")
    method_list = split_list(methods_, list(available()), "method")
    horizons = [int(h) for h in horizon.split(",")]
    # evaluate checks the options, the parameter file and the counts before it reads anything
    ev = evaluate(method_list, scene_list, horizons, protocol=protocol, params=params,
                  options=parse_settings(settings), progress=not quiet, samples=samples, nll_samples=nll_samples,
                  seed=seed, per_sample=per_sample, by_type=by_type, memory=memory)
    click.echo(ev.header())
    click.echo(compact_table(ev.table))
    paths = write(ev, Path(out))
    click.echo("wrote " + ", ".join(str(p) for p in paths))
