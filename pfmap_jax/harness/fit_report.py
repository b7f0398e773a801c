"""The files of a tuning run: the parameter JSON and its loss curve (``pfmap tune``). Host-side.

The tuning stage (``pfmap_jax.tune``) never imports matplotlib; the curve is drawn here.
"""
from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; never a window
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pfmap_jax.tune import FitResult  # noqa: E402


def write_fit(result: FitResult, out) -> tuple[Path, Path]:
    """Write ``out`` (JSON: "params" readable by ``models.pfmap.params_from_json``, "meta", "raw",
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
