"""``pfmap methods``: list the available methods, or (``--options``) every ``--set`` key."""
from __future__ import annotations

import click

from pfmap_jax.methods import available
from pfmap_jax.methods.options import describe
from pfmap_jax.methods.plus import PLUS_DEFAULTS


@click.command("methods")
@click.option("--options", "show_options", is_flag=True,
              help="list every --set KEY=VALUE option: allowed values, default, help and the methods that read it")
def command(show_options):
    """List the available methods (or their options)."""
    if show_options:
        click.echo(describe({"pfmap_plus": dict(PLUS_DEFAULTS)}))
        return
    for name, desc in sorted(available().items()):
        click.echo(f"{name:10s} {desc}")
