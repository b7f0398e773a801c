"""``pfmap evaluate``: score methods on the leave-one-out test sets."""
from __future__ import annotations

from pathlib import Path

import click

from pfmap_jax.cli.common import parse_settings, split_list
from pfmap_jax.data.readers import SCENES
from pfmap_jax.harness.evaluate import compact_table, evaluate, write
from pfmap_jax.errors import DataError
from pfmap_jax.methods import available
from pfmap_jax.methods.options import split as split_options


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
def command(scenes, horizon, methods_, protocol, params, out, settings, quiet):
    """Score methods on the leave-one-out test sets; prints a method x scene table of ADE/FDE and
    writes the full table (success rates too) to OUT/metrics.csv and metrics.md."""
    scene_list = split_list(scenes, SCENES, "scene")
    method_list = split_list(methods_, list(available()), "method")
    horizons = [int(h) for h in horizon.split(",")]
    options = parse_settings(settings)
    split_options(method_list, options)  # a bad --set fails here, before any data is read
    if params is not None and not Path(params).is_file():
        raise DataError(f"{params}: no such parameter file")
    ev = evaluate(method_list, scene_list, horizons, protocol=protocol, params=params, options=options,
                  progress=not quiet)
    click.echo(ev.header())
    click.echo(compact_table(ev.table))
    write(ev, Path(out))
    click.echo(f"wrote {Path(out) / 'metrics.csv'} and {Path(out) / 'metrics.md'}")
