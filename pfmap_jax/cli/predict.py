"""``pfmap predict``: predictions for a user's own track file."""
from __future__ import annotations

import click

from pfmap_jax.cli.common import parse_settings
from pfmap_jax.harness.predict import PREDICT_CHUNK, predict_file
from pfmap_jax.methods import check_name


@click.command("predict")
@click.option("--input", "input_", required=True, type=click.Path(dir_okay=False),
              help="track file: 4-column text 'frame agent_id x y', headed CSV or TrajNet++ ndjson (.gz read too)")
@click.option("--format", "fmt", type=click.Choice(["text", "csv", "ndjson"]), default=None,
              help="input format  [default: by extension: .csv, .ndjson/.json, else text]")
@click.option("--fps", default=None, metavar="F",
              help="samples per second of the file (one frame step = 1/F s)  [default: the ndjson scene rows' "
                   "fps, else 2.5, the ETH/UCY rate]")
@click.option("--frame-step", default=None, metavar="N",
              help="file frames per sample  [default: the most common frame difference inside a track]")
@click.option("--horizon", type=click.IntRange(1, 48), default=12, show_default=True, help="predicted 0.4 s steps")
@click.option("--method", default="cvm", show_default=True, help="see `pfmap methods`")
@click.option("--obstacles", type=click.Path(dir_okay=False), default=None,
              help="OpenTraj map.xml in the file's coordinates, or 'none'  [default: the bundled map of a file in "
                   "the coordinates of a bundled sequence that has one (said on stderr), else none]")
@click.option("--params", type=click.Path(dir_okay=False), default=None, help="tuned weights (JSON from `pfmap tune`)")
@click.option("--set", "settings", multiple=True, metavar="KEY=VALUE",
              help="method option, repeatable; `pfmap methods --options` lists them")
@click.option("--chunk", type=click.IntRange(1, 1 << 22), default=PREDICT_CHUNK, show_default=True,
              help="windows predicted and written at a time (bounds the memory)")
@click.option("--samples", default=None, metavar="K",
              help="K predictions per agent: prediction 0 the method's own, 1..K-1 draws of its sampler  "
                   "[default: the prediction alone]")
@click.option("--seed", default="0", show_default=True, metavar="S", help="seed of the samples")
@click.option("--neighbours", is_flag=True,
              help="TrajNet++ scenes: also predict every other agent seen in each scene's observed frames")
@click.option("--all-windows", is_flag=True,
              help="predict every window even when the file defines TrajNet++ scenes")
@click.option("--memory", "memory", multiple=True, type=click.Path(dir_okay=False), metavar="FILE",
              help="scene memory for pfmap_plus: history track files of the same site and coordinates (any input "
                   "format; repeat --memory for several files)")
@click.option("--memory-fps", "memory_fps", default=None, metavar="F",
              help="samples per second of the memory files  [default: as the input's: the ndjson rows' fps, else "
                   "--fps, else 2.5]")
@click.option("--out", required=True, type=click.Path(dir_okay=False),
              help="predictions: CSV agent_id,start_frame,[sample,]frame,step,x,y, or TrajNet++ ndjson for a "
                   ".ndjson name")
def command(input_, fmt, fps, frame_step, horizon, method, obstacles, params, settings, chunk, samples, seed,
            neighbours, all_windows, memory, memory_fps, out):
    """Predict every window of 8 observed frames of a track file; notes go to stderr.

    The file is resampled to the model's 0.4 s steps when its rate differs (linear
    interpolation inside each track, never extrapolated); output frames are the file's own.
    When the file holds tracks of a bundled ETH/UCY sequence, that sequence leaves the
    database of the data-driven methods (said on stderr). An ndjson file with TrajNet++
    scene rows is predicted scene by scene: each scene's primary pedestrian over the
    scene's last --horizon frames, from the last 8 of its observed frames (TrajNet++
    observes 9), written keyed by the scene's id.
    """
    check_name(method)
    rep = predict_file(input_, out, horizon=horizon, method=method, fmt=fmt, fps=fps, frame_step=frame_step,
                       obstacles=obstacles, params=params, options=parse_settings(settings), chunk=chunk,
                       note=lambda line: click.echo(line, err=True), samples=samples or 0, seed=seed,
                       neighbours=neighbours, all_windows=all_windows, memory=memory, memory_fps=memory_fps)
    t = rep.seconds
    method_s = t["build"] + t["predict"]
    click.echo(f"wrote predictions for {rep.windows} windows ({rep.rows} rows) to {out} in {t['total']:.1f} s: "
               f"host {t['total'] - method_s:.1f} s (read {t['read']:.1f}, windows {t['windows']:.1f}, write "
               f"{t['write']:.1f} overlapped), method {method_s:.1f} s (build {t['build']:.1f}, predict "
               f"{t['predict']:.1f})")
