"""``pfmap tune``: fit the map weights on a scene's training split (writes JSON and a PNG)."""
from __future__ import annotations

from pathlib import Path

import click

from pfmap_jax import tune as tuning
from pfmap_jax.data.readers import SCENES

@click.command("tune")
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
              help="leave-one-out rule for the training candidates (see pfmap_jax/tune/batches.py)")
@click.option("--seed", type=int, default=0, show_default=True)
def command(scene, horizon, steps, out, batch_size, lr, tau, fde_weight, n_train, n_val, eval_every,
            patience, exclude, seed):
    """Tune the map weights with optax; writes PARAMS.json (for --params) and a loss curve."""
    # matplotlib only for the command that draws (measured, see cli/__init__.py)
    from pfmap_jax.harness.fit_report import write_fit

    h = int(horizon)
    tcfg = tuning.TuneConfig(steps=steps, batch_size=batch_size, lr=lr, tau=tau, fde_weight=fde_weight,
                        eval_every=eval_every, patience=patience or None, n_train=n_train,
                        n_val=n_val, exclude=exclude, seed=seed)
    scenes = tuning.POOLED if scene == "pooled" else scene
    result = tuning.fit(scenes, h, tcfg=tcfg, progress=True)
    out = Path(out) if out else Path(f"tuned_{scene}_p{h}.json")
    out, png = write_fit(result, out)
    m = result.meta
    click.echo(f"val ADE/FDE {m['paper_val_ade']:.3f}/{m['paper_val_fde']:.3f} (paper weights) -> "
               f"{m['val_ade']:.3f}/{m['val_fde']:.3f} (best step {m['best_step']} of {m['steps_run']}), "
               f"{m['seconds']:.0f} s")
    click.echo(f"wrote {out} and {png}")
