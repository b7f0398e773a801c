"""``pfmap score``: score any model's predictions against a track file under our protocol."""
from __future__ import annotations

from pathlib import Path

import click

from pfmap_jax.harness.distribution import MIN_OF_K_RULE
from pfmap_jax.harness.score import METRICS, score_file, write


@click.command("score")
@click.option("--pred", required=True, type=click.Path(dir_okay=False),
              help="predictions: our CSV (agent_id,start_frame,[sample,]frame,step,x,y) or TrajNet++ ndjson "
                   "(prediction_number, scene_id)")
@click.option("--truth", required=True, type=click.Path(dir_okay=False), help="track file (any format of predict)")
@click.option("--horizon", type=click.IntRange(1, 48), default=None, help="p; refuse predictions of another length  "
                                                                          "[default: the predictions']")
@click.option("--protocol", type=click.Choice(["sgan", "single"]), default="sgan", show_default=True,
              help="which windows of the truth are samples (as `pfmap evaluate`)")
@click.option("--format", "fmt", type=click.Choice(["text", "csv", "ndjson"]), default=None,
              help="truth format  [default: by extension]")
@click.option("--pred-format", type=click.Choice(["csv", "ndjson"]), default=None,
              help="predictions format  [default: by extension]")
@click.option("--fps", default=None, metavar="F", help="samples per second of the truth file  [default: as predict]")
@click.option("--frame-step", default=None, metavar="N", help="truth file frames per sample  [default: detected]")
@click.option("--all-windows", is_flag=True,
              help="join by windows even when the truth defines TrajNet++ scenes and the predictions carry scene_id")
@click.option("--out", type=click.Path(file_okay=False), default=None, help="also write OUT/score.csv and score.json")
def command(pred, truth, horizon, protocol, fmt, pred_format, fps, frame_step, all_windows, out):
    """Score predictions: ADE/FDE, success rates, min-of-k, col_gt, on the truth's protocol windows.

    A prediction is scored when its (agent_id, start_frame) is a window of the truth under the
    protocol; its frames must line up with the truth's (else an error). A truth with TrajNet++
    scene rows scores scene-keyed ndjson predictions scene by scene, the primary pedestrian
    of each, as TrajNet++'s evaluator does. Notes go to stderr.
    """
    sc = score_file(pred, truth, horizon=horizon, protocol=protocol, fmt=fmt, pred_format=pred_format, fps=fps,
                    frame_step=frame_step, all_windows=all_windows)
    for line in sc.notes:
        click.echo(line, err=True)
    click.echo(sc.header())
    click.echo("| " + " | ".join(METRICS) + " |")
    click.echo("|" + "---|" * len(METRICS))
    click.echo("| " + " | ".join(str(v) if c == "n" else f"{v:.3f}" for c, v in sc.metrics.items()) + " |")
    if sc.k > 1:
        click.echo(MIN_OF_K_RULE)
    if out:
        write(sc, Path(out))
        click.echo(f"wrote {Path(out) / 'score.csv'} and {Path(out) / 'score.json'}")
