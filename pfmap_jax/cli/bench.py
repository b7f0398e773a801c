"""``pfmap bench``: per-stage throughput and the shortest-path references (see ``bench``)."""
from __future__ import annotations

from pathlib import Path

import click

from pfmap_jax.data.readers import SCENES


@click.command("bench")
@click.option("--batch", "batches", type=click.IntRange(1, 1 << 20), multiple=True,
              help="batch size (repeatable)  [default: 256 1024 4096]")
@click.option("--scene", type=click.Choice(SCENES), default="univ", show_default=True,
              help="queries (test split, tiled when smaller) and database (training split)")
@click.option("--horizon", type=click.Choice(["8", "12"]), default="12", show_default=True)
@click.option("--numpy-sample", type=click.IntRange(1, 1 << 20), default=32, show_default=True,
              help="queries the heapq Dijkstra runs per batch size (extrapolated per query)")
@click.option("--scipy-sample", type=click.IntRange(1, 1 << 20), default=None,
              help="queries scipy.sparse.csgraph.dijkstra runs per batch size  [default: all]")
@click.option("--workers", type=click.IntRange(1, 1024), default=None,
              help="threads of relax_batch, processes of the SciPy pool  [default: every CPU]")
@click.option("--repeats", type=click.IntRange(1, 100), default=3, show_default=True)
@click.option("--eval/--no-eval", "with_eval", default=False, show_default=True,
              help="also time the five-scene evaluation of all methods twice (minutes)")
@click.option("--out", type=click.Path(file_okay=False), default="out", show_default=True)
def command(batches, scene, horizon, numpy_sample, scipy_sample, workers, repeats, with_eval, out):
    """Time matching, map, relaxation, path and the whole predictor; writes OUT/bench.json and bench.md."""
    # SciPy (the references) only for the command that uses it (measured, see cli/__init__.py)
    from pfmap_jax.harness import bench as b, bench_report

    cfg = b.BenchConfig(
        batches=tuple(batches) or (256, 1024, 4096), scene=scene, horizon=int(horizon),
        numpy_sample=numpy_sample, scipy_sample=scipy_sample, workers=workers, repeats=repeats,
    )
    res = b.run_bench(cfg, progress=lambda s: click.echo(s, err=True))
    if with_eval:
        click.echo("bench: five-scene evaluation, twice ...", err=True)
        res["evaluation"] = b.time_evaluation()
    bench_report.write(res, Path(out))
    click.echo(bench_report.to_markdown(res))
    click.echo(f"wrote {Path(out) / 'bench.json'} and {Path(out) / 'bench.md'}")
