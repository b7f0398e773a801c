"""The ``pfmap`` command line. Every input problem exits with status 2 and one line."""
from __future__ import annotations

import sys
from pathlib import Path

import click

from .io import SCENES, DataError


def _split_list(value: str, allowed, what: str) -> list:
    items = [v.strip() for v in value.split(",") if v.strip()]
    if value == "all":
        return list(allowed)
    bad = [v for v in items if v not in allowed]
    if bad or not items:
        raise click.BadParameter(f"unknown {what} {', '.join(bad) or value!r}; choose from {', '.join(allowed)}")
    return items


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
def cli():
    """pfmap: personality-aware probabilistic-map pedestrian trajectory prediction (JAX)."""


@cli.command()
@click.option("--scenes", default="all", show_default=True, help="all, or a comma list of eth,hotel,univ,zara1,zara2")
@click.option("--horizon", type=click.Choice(["8", "12", "8,12"]), default="12", show_default=True)
@click.option("--methods", "methods_", default="linear,cvm,sim1,simk,pfmap,pfmap_plus", show_default=True,
              help="comma list; see `pfmap methods`")
@click.option("--protocol", type=click.Choice(["sgan", "single"]), default="sgan", show_default=True)
@click.option("--params", type=click.Path(dir_okay=False), default=None, help="tuned weights (JSON from `pfmap tune`)")
@click.option("--out", type=click.Path(file_okay=False), default="out", show_default=True)
@click.option("--set", "settings", multiple=True, metavar="KEY=VALUE",
              help="method option, repeatable (e.g. terms_off=linearity, n_candidates=5; see docs of methods_pfmap)")
@click.option("--quiet", is_flag=True, help="no progress bar")
def evaluate(scenes, horizon, methods_, protocol, params, out, settings, quiet):
    """Score methods on the leave-one-out test sets; writes OUT/metrics.csv and metrics.md."""
    from . import methods as m
    from .evaluate import evaluate as run, format_table, write

    scene_list = _split_list(scenes, SCENES, "scene")
    method_list = _split_list(methods_, list(m.available()), "method")
    horizons = [int(h) for h in horizon.split(",")]
    ev = run(method_list, scene_list, horizons, protocol=protocol, params=params,
             options=_settings(settings), progress=not quiet)
    click.echo(ev.header())
    click.echo(format_table(ev.table))
    write(ev, Path(out))
    click.echo(f"wrote {Path(out) / 'metrics.csv'} and {Path(out) / 'metrics.md'}")


@cli.command()
def methods():
    """List the available methods."""
    from . import methods as m

    for name, desc in sorted(m.available().items()):
        click.echo(f"{name:10s} {desc}")


@cli.command()
@click.option("--input", "input_", required=True, type=click.Path(dir_okay=False), help="4-column file: frame agent_id x y")
@click.option("--horizon", type=click.IntRange(1, 48), default=12, show_default=True)
@click.option("--method", default="cvm", show_default=True)
@click.option("--obstacles", type=click.Path(dir_okay=False), default=None, help="OpenTraj map.xml in the file's coordinates")
@click.option("--params", type=click.Path(dir_okay=False), default=None)
@click.option("--set", "settings", multiple=True, metavar="KEY=VALUE", help="method option, repeatable")
@click.option("--out", required=True, type=click.Path(dir_okay=False))
def predict(input_, horizon, method, obstacles, params, settings, out):
    """Predict every window of a user's own track file; writes agent_id,start_frame,step,x,y."""
    from . import methods as m
    from .predict import predict_file

    if method not in m.available():
        raise click.BadParameter(f"unknown method {method!r}; choose from {', '.join(sorted(m.available()))}",
                                 param_hint="--method")
    n, notes = predict_file(input_, out, horizon=horizon, method=method, obstacles=obstacles, params=params,
                            options=_settings(settings))
    for line in notes:
        click.echo(line, err=True)
    click.echo(f"wrote predictions for {n} windows ({n * horizon} rows) to {out}")


def _settings(items) -> tuple:
    out = []
    for item in items:
        if "=" not in item:
            raise click.BadParameter(f"expected KEY=VALUE, got {item!r}", param_hint="--set")
        k, v = item.split("=", 1)
        out.append((k.strip(), v.strip()))
    return tuple(out)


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


from .cli_show import show  # noqa: E402
cli.add_command(show)

from .cli_tune import tune  # noqa: E402
cli.add_command(tune)

from .cli_bench import bench  # noqa: E402
cli.add_command(bench)
