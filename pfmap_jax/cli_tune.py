"""``pfmap tune``: fit the map weights on a scene's training split (I/O layer: JSON, PNG).

The core (``pfmap_jax.tune``) never imports matplotlib; the loss curve is drawn here.
"""
from __future__ import annotations

import json
from pathlib import Path

import click

from .io import SCENES


def write_fit(result, out) -> tuple[Path, Path]:
    """Write ``out`` (JSON: "params" readable by ``model.params_from_json``, "meta", "raw",
    "history") and the loss curve ``<out stem>_loss.png`` beside it. Returns both paths."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result.to_json(), indent=1))
    png = out.with_name(out.stem + "_loss.png")
    plot_history(result.history, png, title=f"{result.meta['scene']} p={result.meta['horizon']}",
                 best_step=result.best_step)
    return out, png


def plot_history(history: list, path, *, title: str = "", best_step: int | None = None) -> None:
    """Soft training loss per step (and its running mean) with the hard validation ADE/FDE."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    steps = np.array([h["step"] for h in history if h.get("loss") is not None])
    loss = np.array([h["loss"] for h in history if h.get("loss") is not None])
    ev = [h for h in history if "val_ade" in h]
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    if len(loss):
        ax.plot(steps, loss, color="0.75", lw=0.8, label="train loss (soft, minibatch)")
        w = min(20, len(loss))
        run = np.convolve(loss, np.ones(w) / w, mode="valid")
        ax.plot(steps[w - 1:], run, color="C0", label=f"train loss, mean of {w}")
    ax.plot([h["step"] for h in ev], [h["val_ade"] for h in ev], "o-", color="C1", label="val ADE (hard)")
    ax.set_xlabel("step")
    ax.set_ylabel("metres")
    ax2 = ax.twinx()
    ax2.plot([h["step"] for h in ev], [h["val_fde"] for h in ev], "s--", color="C2", label="val FDE (hard)")
    ax2.set_ylabel("val FDE (m)")
    if best_step is not None:
        ax.axvline(best_step, color="k", ls=":", lw=1, label=f"best step {best_step}")
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], fontsize=7, loc="upper right")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


@click.command()
@click.option("--scene", required=True, type=click.Choice([*SCENES, "pooled"]),
              help="fit on this scene's training split, early-stop on its validation split "
                   "(pooled: all five together); the test split is never read")
@click.option("--horizon", type=click.Choice(["8", "12"]), default="12", show_default=True)
@click.option("--steps", type=click.IntRange(1), default=200, show_default=True)
@click.option("--out", type=click.Path(dir_okay=False), default=None,
              help="parameter JSON (default tuned_<scene>_p<horizon>.json); loss curve <out>_loss.png")
@click.option("--batch-size", type=click.IntRange(1), default=64, show_default=True)
@click.option("--lr", type=float, default=0.05, show_default=True, help="Adam step in raw (log) units")
@click.option("--tau", type=float, default=0.05, show_default=True, help="soft path temperature")
@click.option("--fde-weight", type=float, default=0.0, show_default=True, help="loss = ADE + w * FDE")
@click.option("--n-train", type=click.IntRange(1), default=2000, show_default=True, help="training queries (subsample)")
@click.option("--n-val", type=click.IntRange(1), default=1000, show_default=True, help="validation queries (subsample)")
@click.option("--eval-every", type=click.IntRange(1), default=20, show_default=True)
@click.option("--patience", type=click.IntRange(0), default=5, show_default=True, help="evaluations without improvement before stopping (0: never stop early)")
@click.option("--exclude", type=click.Choice(["file", "structure"]), default="file", show_default=True,
              help="leave-one-out rule for the training candidates (see pfmap_jax.tune)")
@click.option("--seed", type=int, default=0, show_default=True)
def tune(scene, horizon, steps, out, batch_size, lr, tau, fde_weight, n_train, n_val, eval_every,
         patience, exclude, seed):
    """Tune the map weights with optax; writes PARAMS.json (for --params) and a loss curve."""
    from . import tune as T

    h = int(horizon)
    tcfg = T.TuneConfig(steps=steps, batch_size=batch_size, lr=lr, tau=tau, fde_weight=fde_weight,
                        eval_every=eval_every, patience=patience or None, n_train=n_train,
                        n_val=n_val, exclude=exclude, seed=seed)
    scenes = T.POOLED if scene == "pooled" else scene
    result = T.fit(scenes, h, tcfg=tcfg, progress=True)
    out = Path(out) if out else Path(f"tuned_{scene}_p{h}.json")
    out, png = write_fit(result, out)
    m = result.meta
    click.echo(f"val ADE/FDE {m['paper_val_ade']:.3f}/{m['paper_val_fde']:.3f} (paper weights) -> "
               f"{m['val_ade']:.3f}/{m['val_fde']:.3f} (best step {m['best_step']} of {m['steps_run']}), "
               f"{m['seconds']:.0f} s")
    click.echo(f"wrote {out} and {png}")
