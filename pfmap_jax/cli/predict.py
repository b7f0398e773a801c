"""``pfmap predict``: predictions for a user's own track file."""
from __future__ import annotations

import click

from pfmap_jax.cli.common import parse_settings
from pfmap_jax.harness.predict import predict_file
from pfmap_jax.methods import available


@click.command("predict")
@click.option("--input", "input_", required=True, type=click.Path(dir_okay=False), help="4-column file: frame agent_id x y")
@click.option("--horizon", type=click.IntRange(1, 48), default=12, show_default=True)
@click.option("--method", default="cvm", show_default=True)
@click.option("--obstacles", type=click.Path(dir_okay=False), default=None, help="OpenTraj map.xml in the file's coordinates")
@click.option("--params", type=click.Path(dir_okay=False), default=None)
@click.option("--set", "settings", multiple=True, metavar="KEY=VALUE", help="method option, repeatable")
@click.option("--out", required=True, type=click.Path(dir_okay=False))
def command(input_, horizon, method, obstacles, params, settings, out):
    """Predict every window of a user's own track file; writes agent_id,start_frame,step,x,y."""
    if method not in available():
        raise click.BadParameter(f"unknown method {method!r}; choose from {', '.join(sorted(available()))}",
                                 param_hint="--method")
    n, notes = predict_file(input_, out, horizon=horizon, method=method, obstacles=obstacles, params=params,
                            options=parse_settings(settings))
    for line in notes:
        click.echo(line, err=True)
    click.echo(f"wrote predictions for {n} windows ({n * horizon} rows) to {out}")
