"""``pfmap methods``: list the available methods."""
from __future__ import annotations

import click

from pfmap_jax.methods import available


@click.command("methods")
def command():
    """List the available methods."""
    for name, desc in sorted(available().items()):
        click.echo(f"{name:10s} {desc}")
