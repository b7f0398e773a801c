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
from pfmap_jax.harness.metrics import summarize
from pfmap_jax.methods import Context, make as make_method
from pfmap_jax.methods.options import split as split_options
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
) -> Evaluation:
    """Score each method on each scene's test split at each horizon.

    ``part="val"`` scores the validation split instead (for choosing settings without
    looking at the test set; the database is always the training split).
    ``max_samples``: a scene with more samples is scored on an even-stride subsample
    (the printed counts and fingerprints say which samples were scored).
    ``options``: (key, value) pairs; each method receives only the keys it reads, and a key
    that no method in ``methods`` reads is an error (``methods.options.split``).
    """
    per_method = split_options(methods, options)  # checked before anything is built
    rows, samples, prints, seconds, extra = [], {}, {}, {}, {}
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
        ctx = Context(window=window, scene=scene, params=params, options=per_method[method])
        predictor = make_method(method, ctx)
        t0 = time.perf_counter()
        forecast = predictor.predict(batch)
        seconds[(scene, method, h)] = time.perf_counter() - t0
        truth = world_future(batch)
        rows.append({"scene": scene, "method": method, "horizon": h, **summarize(forecast.world, truth)})
        if forecast.diagnostics is not None:
            extra.setdefault(method, {})[(scene, h)] = forecast.diagnostics
    rows += average_rows(rows)
    table = pd.DataFrame(rows)[COLUMNS]
    return Evaluation(table, protocol, samples, prints, seconds, extra)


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


def compact_table(table: pd.DataFrame, digits: int = 3) -> str:
    """Method x scene table of ``ade/fde`` per horizon (the avg column last), for the terminal."""
    out = []
    for h, t in table.groupby("horizon", sort=False):
        scenes = [s for s in dict.fromkeys(t["scene"]) if s != "avg"] + (["avg"] if (t["scene"] == "avg").any() else [])
        cell = {(r.method, r.scene): f"{r.ade:.{digits}f}/{r.fde:.{digits}f}" for r in t.itertuples()}
        methods = list(dict.fromkeys(t["method"]))
        w0 = max(len("method"), *(len(m) for m in methods))
        ws = [max(len(s), *(len(cell.get((m, s), "")) for m in methods)) for s in scenes]
        out.append(f"ADE/FDE (m), p = {h}")
        out.append("  ".join([f"{'method':{w0}s}"] + [f"{s:>{w}s}" for s, w in zip(scenes, ws)]))
        for m in methods:
            out.append("  ".join([f"{m:{w0}s}"] + [f"{cell.get((m, s), '-'):>{w}s}" for s, w in zip(scenes, ws)]))
    return "\n".join(out)


def write(ev: Evaluation, out: Path) -> None:
    """``out/metrics.csv`` and ``out/metrics.md`` (with protocol, counts and fingerprints)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ev.table.to_csv(out / "metrics.csv", index=False, float_format="%.4f")
    (out / "metrics.md").write_text(
        "# Evaluation\n\n```\n" + ev.header() + "\n```\n\n" + format_table(ev.table) + "\n"
    )
