"""The ``pfmap`` command line: one module per subcommand; every input problem exits with status 2
and one line. ``show``, ``tune`` and ``bench`` import matplotlib or SciPy inside the command
(0.8 s off every other call)."""
from __future__ import annotations

import sys

import click

from pfmap_jax.cli import bench, cache, evaluate, methods, predict, score, show, tune
from pfmap_jax.errors import DataError


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--no-cache", is_flag=True,
              help="do not use the compilation cache in ~/.cache/pfmap_jax (also PFMAP_NO_CACHE=1; the folder: "
                   "PFMAP_CACHE_DIR or XDG_CACHE_HOME)")
def cli(no_cache):
    """pfmap: personality-aware probabilistic-map pedestrian trajectory prediction (JAX).

    Compiled programs are cached on disk, so a second process starts warm.
    """
    if not no_cache:
        cache.enable()


cli.add_command(evaluate.command)
cli.add_command(methods.command)
cli.add_command(predict.command)
cli.add_command(score.command)
cli.add_command(show.command)
cli.add_command(tune.command)
cli.add_command(bench.command)


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def main(argv=None):
    """Entry point: every input problem (``DataError``, click's usage errors, an ``OSError`` of a
    user's path) -> ``error: ...`` on one line of stderr, exit status 2, never a traceback; bare
    ``pfmap`` prints the usage and help on stderr, status 2."""
    try:
        cli.main(args=argv, prog_name="pfmap", standalone_mode=False)
    except (click.exceptions.Abort, KeyboardInterrupt):
        click.echo("aborted", err=True)
        sys.exit(130)
    except click.exceptions.NoArgsIsHelpError as err:
        # bare ``pfmap``: the usage and the help as click lays them out, on stderr, with click's
        # status for a group called without a command (2; ``pfmap --help`` prints it with 0)
        click.echo(err.format_message(), err=True)
        sys.exit(err.exit_code)
    except click.UsageError as err:
        where = f" (see `{err.ctx.command_path} --help`)" if err.ctx is not None else ""
        click.echo(f"error: {_one_line(err.format_message())}{where}", err=True)
        sys.exit(2)
    except click.ClickException as err:
        click.echo(f"error: {_one_line(err.format_message())}", err=True)
        sys.exit(2)
    except DataError as err:
        click.echo(f"error: {_one_line(err)}", err=True)
        sys.exit(2)
    except OSError as err:
        what = f"{err.filename}: " if getattr(err, "filename", None) else ""
        click.echo(f"error: {what}{_one_line(err.strerror or err)}", err=True)
        sys.exit(2)
    sys.exit(0)
