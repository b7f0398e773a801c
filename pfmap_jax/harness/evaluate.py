"""Evaluation harness: leave-one-out test sets, named methods, metric tables. Host-side."""
from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from pfmap_jax.data.readers import SCENES
from pfmap_jax.data.windows import WindowConfig, fingerprint, scene_batch
from pfmap_jax.harness.metrics import errors, summarize
from pfmap_jax.methods import Context, make as make_method
from pfmap_jax.types import Batch, to_world

COLUMNS = ["scene", "method", "horizon", "n", "ade", "fde", "success_1_2s", "success_final"]


@dataclasses.dataclass
class Evaluation:
    """A finished evaluation: the metric table and what it was computed on."""

    table: pd.DataFrame  # COLUMNS; one row per (scene, method, horizon) plus scene == "avg"
    protocol: str
    samples: dict  # (scene, horizon) -> n
    fingerprints: dict  # (scene, horizon) -> hash of the windows
    seconds: dict  # (scene, method, horizon) -> wall seconds of prediction
    extra: dict = dataclasses.field(default_factory=dict)  # method -> {(scene, horizon): Diagnostics}
    # (scene, method, horizon) -> {"ade", "fde": [B] per window, "file", "start_frame": [B]}
    # when ``evaluate(per_sample=True)``: paired comparisons and bootstraps without a second read
    per_sample: dict = dataclasses.field(default_factory=dict)

    def header(self) -> str:
        lines = [f"protocol: {self.protocol}"]
        for (scene, h), n in self.samples.items():
            lines.append(f"  {scene:6s} p={h:2d}: {n:6d} samples, windows {self.fingerprints[(scene, h)]}")
        return "\n".join(lines)


def average_rows(rows: list[dict]) -> list[dict]:
    """The literature's average: the mean of the per-scene figures (not sample-weighted)."""
    df = pd.DataFrame(rows)
    out = []
    for (method, h), g in df.groupby(["method", "horizon"], sort=False):
        r = {"scene": "avg", "method": method, "horizon": h, "n": int(g["n"].sum())}
        for c in ["ade", "fde", "success_1_2s", "success_final"]:
            r[c] = float(g[c].mean())
        out.append(r)
    return out


def evaluate(
    methods: list[str],
    scenes: list[str] = list(SCENES),
    horizons: list[int] = [12],
    *,
    protocol: str = "sgan",
    params: str | None = None,
    options: tuple = (),
    progress: bool = True,
    part: str = "test",
    max_samples: int | None = None,
    per_sample: bool = False,
) -> Evaluation:
    """Score each method on each scene's test split at each horizon.

    ``part="val"`` scores the validation split instead (for choosing settings without
    looking at the test set; the database is always the training split).
    ``max_samples``: a scene with more samples is scored on an even-stride subsample
    (the printed counts and fingerprints say which samples were scored).
    ``per_sample``: keep every window's ADE and FDE (``Evaluation.per_sample``).
    """
    rows, samples, prints, seconds, extra, kept = [], {}, {}, {}, {}, {}
    jobs = [(h, s, m) for h in horizons for s in scenes for m in methods]
    bar = tqdm(jobs, desc="evaluate", disable=not progress, file=sys.stderr, leave=False)
    for h, scene, method in bar:
        bar.set_postfix_str(f"{scene} p={h} {method}")
        window = WindowConfig(pred_len=h, protocol=protocol)
        batch = scene_batch(scene, part, window)
        if max_samples is not None and batch.size > max_samples:
            batch = batch.take(np.arange(0, batch.size, -(-batch.size // max_samples)))
        samples[(scene, h)] = batch.size
        prints[(scene, h)] = fingerprint(batch, window)
        ctx = Context(window=window, scene=scene, params=params, options=options)
        predictor = make_method(method, ctx)
        t0 = time.perf_counter()
        forecast = predictor.predict(batch)
        seconds[(scene, method, h)] = time.perf_counter() - t0
        truth = world_future(batch)
        rows.append({"scene": scene, "method": method, "horizon": h, **summarize(forecast.world, truth)})
        if forecast.diagnostics is not None:
            extra.setdefault(method, {})[(scene, h)] = forecast.diagnostics
        if per_sample:
            e = errors(forecast.world, truth)  # [B, p]
            kept[(scene, method, h)] = {"ade": e.mean(axis=1), "fde": e[:, -1],
                                        "file": np.asarray(batch.scene), "start_frame": np.asarray(batch.start_frame)}
    rows += average_rows(rows)
    table = pd.DataFrame(rows)[COLUMNS]
    return Evaluation(table, protocol, samples, prints, seconds, extra, kept)


def world_future(batch: Batch) -> np.ndarray:
    """The true futures in world coordinates [B, p, 2]."""
    return to_world(batch.fut, batch.origin, batch.rotation)


def format_table(table: pd.DataFrame, digits: int = 3) -> str:
    """Markdown table, one row per (scene, method, horizon)."""
    t = table.copy()
    for c in ["ade", "fde", "success_1_2s", "success_final"]:
        t[c] = t[c].map(lambda v: f"{v:.{digits}f}")
    head = "| " + " | ".join(t.columns) + " |"
    sep = "|" + "|".join("---" for _ in t.columns) + "|"
    body = ["| " + " | ".join(str(v) for v in row) + " |" for row in t.itertuples(index=False)]
    return "\n".join([head, sep, *body])


def write(ev: Evaluation, out: Path) -> None:
    """``out/metrics.csv`` and ``out/metrics.md`` (with protocol, counts and fingerprints)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ev.table.to_csv(out / "metrics.csv", index=False, float_format="%.4f")
    (out / "metrics.md").write_text(
        "# Evaluation\n\n```\n" + ev.header() + "\n```\n\n" + format_table(ev.table) + "\n"
    )
