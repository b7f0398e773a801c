"""Evaluation harness: leave-one-out test sets, named methods, metric tables. Host-side.

``evaluate(..., samples=K)`` also draws K futures per agent from every method that
samples (``methods.base``; deterministic methods count as k = 1) and adds the sampled
columns; collisions are reported for every method. Conventions: ``harness.agent_scores``.
"""
from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from pfmap_jax.data.readers import SCENES
from pfmap_jax.data.windows import WindowConfig, fingerprint, scene_batch, scene_others
from pfmap_jax.errors import DataError
from pfmap_jax.harness.agent_scores import RULES, score_rows, world_future
from pfmap_jax.harness.categories import TYPE_NAMES
from pfmap_jax.harness.metrics import summarize
from pfmap_jax.harness.memory import MEMORY_CHOICES, scene_memory
from pfmap_jax.harness.noise import noisy_scene_batch
from pfmap_jax.methods import Context, make as make_method
from pfmap_jax.methods.base import check_count
from pfmap_jax.methods.options import split as split_options

COLUMNS = ["scene", "method", "horizon", "n", "ade", "fde", "success_1_2s", "success_final", "col_gt", "col_pred"]
SAMPLE_COLUMNS = ["k", "min_ade_k", "min_fde_k", "nll_kde"]  # added with ``samples``
METRICS = ["ade", "fde", "success_1_2s", "success_final", "col_gt", "col_pred", "min_ade_k", "min_fde_k", "nll_kde"]
TYPE_COLUMNS = ["scene", "method", "horizon", "type", "name", "n"]  # then the metric columns of the table
PER_SAMPLE_COLUMNS = ["scene", "horizon", "method", "frame", "agent_id", "ade", "fde", "min_ade_k", "min_fde_k",
                      "col_gt", "sequence", "k", "col_pred", "nll_kde", "type"]
FRAME_NOTE = ("samples.csv: frame = the window's first observed frame, which is TrajNet++'s scene start "
              "(a TrajNet++ scene is the f + p frames of one window); sequence = the source file.")


@dataclasses.dataclass
class Evaluation:
    """A finished evaluation: the metric table and what it was computed on."""

    table: pd.DataFrame  # COLUMNS (+ SAMPLE_COLUMNS); one row per (scene, method, horizon) plus scene == "avg"
    protocol: str
    samples: dict  # (scene, horizon) -> n
    fingerprints: dict  # (scene, horizon) -> hash of the windows
    seconds: dict  # (scene, method, horizon) -> wall seconds of prediction
    extra: dict = dataclasses.field(default_factory=dict)  # method -> {(scene, horizon): Diagnostics}
    k: int = 0  # samples per agent asked for (0: none)
    nll_samples: int = 0  # samples of the KDE
    seed: int = 0
    samplers: dict = dataclasses.field(default_factory=dict)  # method -> one line: what its samples are
    by_type: pd.DataFrame | None = None  # TYPE_COLUMNS (+ sampled), with ``by_type``
    type_counts: dict = dataclasses.field(default_factory=dict)  # (scene, horizon) -> {type: n}
    per_sample: pd.DataFrame | None = None  # PER_SAMPLE_COLUMNS, with ``per_sample``

    def header(self) -> str:
        lines = [f"protocol: {self.protocol}"]
        for (scene, h), n in self.samples.items():
            lines.append(f"  {scene:6s} p={h:2d}: {n:6d} samples, windows {self.fingerprints[(scene, h)]}")
        if self.k:
            lines.append(f"samples: k = {self.k} per agent, KDE of S = {self.nll_samples}, seed {self.seed}")
            lines += [f"  {m}: {note}" for m, note in self.samplers.items()]
            lines += [f"  rule: {r}" for r in RULES]
        else:
            lines.append("collisions (col_gt, col_pred): " + RULES[-1].split(": ", 1)[1])
        for (scene, h), c in self.type_counts.items():
            lines.append(f"  types {scene:6s} p={h:2d}: " + ", ".join(
                f"{TYPE_NAMES[t]} {c.get(t, 0)}" for t in sorted(TYPE_NAMES)))
        return "\n".join(lines)


def average_rows(rows: list[dict], keys=("method", "horizon")) -> list[dict]:
    """The literature's average: the mean of the per-scene figures (not sample-weighted)."""
    df = pd.DataFrame(rows)
    out = []
    for key, g in df.groupby(list(keys), sort=False):
        r = {"scene": "avg", **dict(zip(keys, key if isinstance(key, tuple) else (key,))), "n": int(g["n"].sum())}
        for c in METRICS:
            if c in g:
                r[c] = float(g[c].mean())
        if "k" in g:
            r["k"] = int(g["k"].iloc[0])
        if "type" in r:
            r["name"] = TYPE_NAMES[int(r["type"])]
        out.append(r)
    return out


def _summary(scores, idx, world, truth, k) -> dict:
    """Metric columns of the rows ``idx`` of one (scene, method, horizon)."""
    r = summarize(world[idx], truth[idx])
    r["col_gt"] = float(scores.col_gt[idx].mean()) if len(idx) else np.nan
    r["col_pred"] = float(scores.col_pred[idx].mean()) if len(idx) else np.nan
    if k:
        r["k"] = k
        for c in ("min_ade_k", "min_fde_k", "nll_kde"):
            v = getattr(scores, c)[idx]
            r[c] = float(v.mean()) if len(idx) and np.isfinite(v).all() else np.nan
    return r


def _checked(methods, options, params, samples, nll_samples, seed, memory, part):
    """Every argument of ``evaluate`` checked once, before anything is read or built (one line
    each): (options per method, k, s, seed)."""
    per_method = split_options(methods, options)
    if params is not None and not Path(params).is_file():
        raise DataError(f"{params}: no such parameter file")
    k = 0 if samples is None or (not isinstance(samples, str) and samples == 0) else check_count(samples, "--samples")
    s = check_count(nll_samples, "--nll-samples", least=2) if nll_samples is not None else k
    if nll_samples is not None and not k:
        raise DataError("--nll-samples needs --samples K")
    seed = check_count(seed, "--seed", least=0)
    if memory not in MEMORY_CHOICES:
        raise DataError(f"--memory {memory}: expected {' | '.join(MEMORY_CHOICES)}")
    if memory != "none" and part != "test":
        raise DataError("--memory auto scores the test splits only (a validation window's memory leaves its own "
                        "recording out: experiments/select_memory.py)")
    return per_method, k, s, seed


def _per_sample_rows(scene, h, method, batch, scores, kk, by_type) -> pd.DataFrame:
    """``PER_SAMPLE_COLUMNS``: one row per scored agent of one (scene, method, horizon)."""
    return pd.DataFrame({
        "scene": scene, "horizon": h, "method": method, "frame": batch.start_frame,
        "agent_id": batch.agent_id, "ade": scores.ade, "fde": scores.fde, "min_ade_k": scores.min_ade_k,
        "min_fde_k": scores.min_fde_k, "col_gt": scores.col_gt, "sequence": batch.scene, "k": kk,
        "col_pred": scores.col_pred, "nll_kde": scores.nll_kde, "type": scores.type if by_type else 0,
    })[PER_SAMPLE_COLUMNS]


def evaluate(methods: list[str], scenes: list[str] = list(SCENES), horizons: list[int] = [12], *,
             protocol: str = "sgan", params: str | None = None, options: tuple = (), progress: bool = True,
             part: str = "test", max_samples: int | None = None, samples: int = 0, nll_samples: int | None = None,
             seed: int = 0, by_type: bool = False, per_sample: bool = False, noise: float = 0.0,
             memory: str = "none") -> Evaluation:
    """Score each method on each scene's test split at each horizon.

    Args:
      part: ``"val"`` scores the validation split (the database is always the training split).
      max_samples: score a larger scene on an even-stride subsample (counts and fingerprints say
        which).
      samples: K >= 1 sampled futures per agent from every method that samples (best-of-K,
        collisions over the K), the KDE NLL over ``nll_samples`` (default K); deterministic methods
        are scored with k = 1.
      by_type: a table per TrajNet++ type; per_sample: one row per scored agent.
      noise: metres of Gaussian noise on every position before windowing (``harness.noise``).
      memory: ``none`` or ``auto`` (the site's training files, ``harness.memory.scene_memory``).
      options: (key, value) pairs, each method given the keys it reads (``methods.options.split``)."""
    per_method, k, s, seed = _checked(methods, options, params, samples, nll_samples, seed, memory, part)
    memories = {}
    rows, samples_n, prints, seconds, extra, notes = [], {}, {}, {}, {}, {}
    type_rows, per_rows, type_counts = [], [], {}
    jobs = [(h, sc, m) for h in horizons for sc in scenes for m in methods]
    bar = tqdm(jobs, desc="evaluate", disable=not progress, file=sys.stderr, leave=False)
    for h, scene, method in bar:
        bar.set_postfix_str(f"{scene} p={h} {method}")
        window = WindowConfig(pred_len=h, protocol=protocol)
        batch = scene_batch(scene, part, window) if not noise else noisy_scene_batch(scene, part, window, noise)[0]
        if max_samples is not None and batch.size > max_samples:
            batch = batch.take(np.arange(0, batch.size, -(-batch.size // max_samples)))
        samples_n[(scene, h)] = batch.size
        prints[(scene, h)] = fingerprint(batch, window)
        if scene not in memories:
            memories[scene] = scene_memory(scene, memory, sigma=noise) if memory != "none" else None
        ctx = Context(window=window, scene=scene, params=params, options=per_method[method], memory=memories[scene])
        predictor = make_method(method, ctx)
        sampled = bool(k) and predictor.can_sample
        t0 = time.perf_counter()
        forecast = predictor.predict(batch, samples=max(k, s) if sampled else 0, seed=seed)
        seconds[(scene, method, h)] = time.perf_counter() - t0
        if k:
            notes[method] = predictor.sampler_note + ("" if sampled else " (scored with k = 1)")
        drawn = forecast.samples if sampled else forecast.world[:, None]
        kk, ss = (k, s) if sampled else (1, 1)
        scores = score_rows(batch, forecast.world, drawn, k=kk, s=ss, others=scene_others(scene, part, window),
                            types=by_type)
        truth = world_future(batch)
        everyone = np.arange(batch.size)
        rows.append({"scene": scene, "method": method, "horizon": h,
                     **_summary(scores, everyone, forecast.world, truth, kk if k else 0)})
        if by_type:
            type_counts[(scene, h)] = {int(t): int((scores.type == t).sum()) for t in TYPE_NAMES}
            for t, name in TYPE_NAMES.items():
                idx = np.flatnonzero(scores.type == t)
                type_rows.append({"scene": scene, "method": method, "horizon": h, "type": t, "name": name,
                                  **_summary(scores, idx, forecast.world, truth, kk if k else 0)})
        if per_sample:
            per_rows.append(_per_sample_rows(scene, h, method, batch, scores, kk, by_type))
        if forecast.diagnostics is not None:
            extra.setdefault(method, {})[(scene, h)] = forecast.diagnostics
    rows += average_rows(rows)
    table = pd.DataFrame(rows)[COLUMNS + (SAMPLE_COLUMNS if k else [])]
    types_table = None
    if by_type:
        type_rows += average_rows(type_rows, keys=("method", "horizon", "type"))
        types_table = pd.DataFrame(type_rows)[TYPE_COLUMNS + COLUMNS[4:] + (SAMPLE_COLUMNS if k else [])]
    per = pd.concat(per_rows, ignore_index=True) if per_sample and per_rows else None
    return Evaluation(table, protocol, samples_n, prints, seconds, extra, k=k, nll_samples=s if k else 0, seed=seed,
                      samplers=notes, by_type=types_table, type_counts=type_counts, per_sample=per)


def format_table(table: pd.DataFrame, digits: int = 3) -> str:
    """Markdown table, one row per (scene, method, horizon)."""
    t = table.copy()
    for c in METRICS:
        if c in t:
            t[c] = t[c].map(lambda v: "" if pd.isna(v) else f"{v:.{digits}f}")
    head = "| " + " | ".join(t.columns) + " |"
    sep = "|" + "|".join("---" for _ in t.columns) + "|"
    body = ["| " + " | ".join(str(v) for v in row) + " |" for row in t.itertuples(index=False)]
    return "\n".join([head, sep, *body])


def compact_table(table: pd.DataFrame, digits: int = 3) -> str:
    """Method x scene tables for the terminal (the avg column last), per horizon: ``ade/fde``, and
    when the table has sampled columns ``min_ade_k/min_fde_k`` and ``nll_kde`` too (empty for a
    method scored with k = 1)."""
    def num(v):
        return "" if pd.isna(v) else f"{v:.{digits}f}"

    blocks = [("ADE/FDE (m)", lambda r: f"{num(r.ade)}/{num(r.fde)}")]
    if "min_ade_k" in table:
        k = int(table["k"].max())
        blocks += [(f"best of k = {k} (k = 1 for deterministic methods): min_ade_k/min_fde_k (m)",
                    lambda r: f"{num(r.min_ade_k)}/{num(r.min_fde_k)}"),
                   (f"nll_kde (KDE of the samples; empty for k = 1)", lambda r: num(r.nll_kde) or "-")]
    out = []
    for h, t in table.groupby("horizon", sort=False):
        scenes = [s for s in dict.fromkeys(t["scene"]) if s != "avg"] + (["avg"] if (t["scene"] == "avg").any() else [])
        methods = list(dict.fromkeys(t["method"]))
        for title, fmt in blocks:
            cell = {(r.method, r.scene): fmt(r) for r in t.itertuples()}
            w0 = max(len("method"), *(len(m) for m in methods))
            ws = [max(len(s), *(len(cell.get((m, s), "")) for m in methods)) for s in scenes]
            out.append(f"{title}, p = {h}")
            out.append("  ".join([f"{'method':{w0}s}"] + [f"{s:>{w}s}" for s, w in zip(scenes, ws)]))
            for m in methods:
                out.append("  ".join([f"{m:{w0}s}"] + [f"{cell.get((m, s), '-'):>{w}s}" for s, w in zip(scenes, ws)]))
    return "\n".join(out)


def write(ev: Evaluation, out: Path) -> list[Path]:
    """``out/metrics.csv`` and ``out/metrics.md`` (with protocol, counts and fingerprints);
    ``metrics_by_type.csv`` and ``samples.csv`` when they were computed. Returns the paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ev.table.to_csv(out / "metrics.csv", index=False, float_format="%.4f")
    md = "# Evaluation\n\n```\n" + ev.header() + "\n```\n\n" + format_table(ev.table) + "\n"
    paths = [out / "metrics.csv", out / "metrics.md"]
    if ev.by_type is not None:
        ev.by_type.to_csv(out / "metrics_by_type.csv", index=False, float_format="%.4f")
        md += "\n## By TrajNet++ type\n\n" + format_table(ev.by_type) + "\n"
        paths.append(out / "metrics_by_type.csv")
    if ev.per_sample is not None:
        ev.per_sample.to_csv(out / "samples.csv", index=False, float_format="%.4f")
        md += "\n" + FRAME_NOTE + "\n"
        paths.append(out / "samples.csv")
    (out / "metrics.md").write_text(md)
    return paths
