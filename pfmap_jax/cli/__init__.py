"""The ``pfmap`` command line: one module per subcommand. Every input problem exits with
status 2 and one line.

Start-up: the subcommands that draw or time (``show``, ``tune``, ``bench``) import
matplotlib or SciPy inside the command, not here. Measured on the 2-core machine (best of
5): ``pfmap --help`` takes 2.5 s with them lazy and 3.3 s with them imported here, and
every other ``pfmap`` call would pay the same 0.8 s; the rest is importing the package
(JAX).
"""
from __future__ import annotations

import sys

import click

from pfmap_jax.cli import bench, evaluate, methods, predict, show, tune
from pfmap_jax.errors import DataError


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
def cli():
    """pfmap: personality-aware probabilistic-map pedestrian trajectory prediction (JAX)."""


cli.add_command(evaluate.command)
cli.add_command(methods.command)
cli.add_command(predict.command)
cli.add_command(show.command)
cli.add_command(tune.command)
cli.add_command(bench.command)


def main(argv=None):
    """Entry point: DataError -> one line on stderr, exit status 2."""
    try:
        cli.main(args=argv, prog_name="pfmap", standalone_mode=False)
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        sys.exit(130)
    except click.ClickException as err:
        err.show()
        sys.exit(err.exit_code)
    except DataError as err:
        click.echo(f"error: {err}", err=True)
        sys.exit(2)
    sys.exit(0)
