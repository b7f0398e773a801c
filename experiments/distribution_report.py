"""Sampled metrics on the TEST splits (issue 12): results/distribution.md and .csv.

Runs the harness's ``evaluate`` exactly as ``pfmap evaluate --samples K --per-sample`` does
(K = 20 by default, p = 8 and 12, the five leave-one-out scenes) for cvm (noisy CV), simk
(top-k modes), pfmap (map sampler) and pfmap_plus (noisy steps around its prediction), and
reports per scene: deterministic ADE/FDE beside min_ade_k/min_fde_k, nll_kde, col_gt and
col_pred; the printed min-of-k rule and the Social-GAN note; the scenes on which each
method's NLL beats cvm's; a paired bootstrap (agents resampled within each scene) of the
per-agent min-FDE difference to cvm; and the issue's targets, met or missed, by how much.

Run: python experiments/distribution_report.py [--methods cvm,simk,pfmap,pfmap_plus]
     [--max-samples N] [--horizons 8,12] [--samples 20] [--seed 0] [--runs DIR] [--rerun pfmap_plus]
Each method is evaluated on its own and kept in --runs (pickled ``Evaluation``), so that
after a method changes (the new pfmap_plus) only it is rerun: ``--rerun pfmap_plus``.
``--max-samples N`` scores a scene with more samples on an even-stride subsample (said so in
the md, with every scene's count). Nothing here chooses a setting: the samplers' settings
are the validation-calibrated tables (results/calibration.md).
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import pickle
import time
from pathlib import Path

import numpy as np
import pandas as pd

from pfmap_jax.data.readers import SCENES
from pfmap_jax.harness.evaluate import average_rows, evaluate
from pfmap_jax.harness.sections import keep_sections
from pfmap_jax.methods import available

OUT = Path(__file__).resolve().parents[1] / "results"
BASE = "cvm"
TARGET_MIN = (0.30, 0.52)  # issue 12: pfmap_plus best-of-20, five-scene average at p = 12
BOOT = 2000


def merged(runs):
    """One Evaluation from per-method ones of the same scenes, horizons, K and seed."""
    first = runs[0]
    for ev in runs[1:]:
        if ev.fingerprints != first.fingerprints or (ev.k, ev.nll_samples, ev.seed) != (first.k, first.nll_samples,
                                                                                           first.seed):
            raise SystemExit("the per-method runs scored different windows or samples; rerun them (--rerun)")
    rows = pd.concat([ev.table[ev.table.scene != "avg"] for ev in runs], ignore_index=True)
    rows = rows.sort_values(["horizon"], kind="stable")
    table = pd.concat([rows, pd.DataFrame(average_rows(rows.to_dict("records")))], ignore_index=True)
    table = table[first.table.columns].sort_values(["horizon"], kind="stable", ignore_index=True)
    seconds, extra, samplers = {}, {}, {}
    for ev in runs:
        seconds.update(ev.seconds), extra.update(ev.extra), samplers.update(ev.samplers)
    return dataclasses.replace(first, table=table, seconds=seconds, extra=extra, samplers=samplers,
                               per_sample=pd.concat([ev.per_sample for ev in runs], ignore_index=True))


def paired_bootstrap(per: pd.DataFrame, method: str, horizon: int, rng) -> dict:
    """Per-agent min_fde_k(method) - min_fde_k(cvm): the mean per scene and the five-scene
    average of the means, each with a 95% interval from BOOT resamples of the agents (within
    each scene; the same resample for both methods: paired)."""
    out, boot_avg = {}, []
    for scene in dict.fromkeys(per["scene"]):
        a = per[(per.scene == scene) & (per.horizon == horizon) & (per.method == method)]
        b = per[(per.scene == scene) & (per.horizon == horizon) & (per.method == BASE)]
        keys = ["sequence", "frame", "agent_id"]
        assert (a[keys].to_numpy() == b[keys].to_numpy()).all(), "the methods scored different agents"
        d = a["min_fde_k"].to_numpy() - b["min_fde_k"].to_numpy()
        idx = rng.integers(0, len(d), (BOOT, len(d)))
        means = d[idx].mean(axis=1)
        out[scene] = (d.mean(), *np.percentile(means, [2.5, 97.5]))
        boot_avg.append(means)
    avg = np.mean(boot_avg, axis=0)
    out["avg"] = (np.mean([v[0] for v in out.values()]), *np.percentile(avg, [2.5, 97.5]))
    return out


def _f(v, d=3) -> str:
    return "" if pd.isna(v) else f"{v:.{d}f}"


def report(ev, args, seconds, load, reused=()) -> str:
    t = ev.table
    methods = list(dict.fromkeys(t["method"]))
    md = ["# Distributions on the test splits (issue 12)", "",
          f"Written by `python experiments/distribution_report.py --methods {','.join(methods)} --samples {args.samples}"
          + (f" --max-samples {args.max_samples}" if args.max_samples else "")
          + f" --horizons {args.horizons}` (this run {seconds:.0f} s, load average at the start {load}; "
          f"evaluations of {', '.join(reused) or 'no method'} reused from earlier runs of the same settings, "
          "their prediction times in the Timing table), through "
          "`harness.evaluate.evaluate`, what `pfmap evaluate --samples K --per-sample` runs. "
          "Deterministic ADE/FDE are each method's single prediction; the sampled columns use its K samples "
          "(a method that does not sample is scored with k = 1). The samplers' settings are the tables chosen "
          "on validation NLL (results/calibration.md); the test splits chose nothing.", ""]
    if args.max_samples:
        md += [f"**Subsample:** a scene with more than {args.max_samples} test samples is scored on an even-stride "
               "subsample of about that many (for time; counts below). The numbers are not the full test sets'.", ""]
    md += ["The methods, as this code describes them (`pfmap methods`):", ""]
    md += [f"- {m}: {available()[m]}" for m in methods] + [""]
    md += ["```", ev.header(), "```", ""]
    for h, th in t.groupby("horizon", sort=False):
        md += [f"## p = {h}", "", "| scene | method | n | ADE/FDE | min_ade_k/min_fde_k | nll_kde | col_gt | col_pred |",
               "|---|---|---|---|---|---|---|---|"]
        for r in th.itertuples():
            md.append(f"| {r.scene} | {r.method} | {r.n} | {_f(r.ade)}/{_f(r.fde)} | {_f(r.min_ade_k)}/"
                      f"{_f(r.min_fde_k)} | {_f(r.nll_kde)} | {_f(r.col_gt, 4)} | {_f(r.col_pred, 4)} |")
        md.append("")
        if BASE in methods:
            base = th[(th.method == BASE) & (th.scene != "avg")].set_index("scene")
            md += [f"NLL wins against {BASE} (noisy CV), p = {h}:", ""]
            for m in methods:
                if m == BASE:
                    continue
                own = th[(th.method == m) & (th.scene != "avg")].set_index("scene")
                if own["nll_kde"].isna().all():
                    md.append(f"- {m}: no NLL (deterministic)")
                    continue
                wins = [s for s in own.index if own.loc[s, "nll_kde"] < base.loc[s, "nll_kde"]]
                md.append(f"- {m}: {len(wins)} of {len(own)} scenes" + (f" ({', '.join(wins)})" if wins else ""))
            md += ["", f"Paired bootstrap of per-agent min_fde_k({args.samples}) minus {BASE}'s, p = {h} "
                   f"(mean [95% interval], {BOOT} resamples; negative: better than {BASE}):", "",
                   "| method | " + " | ".join([*_scenes_of(th), "avg"]) + " |",
                   "|---" * (len(_scenes_of(th)) + 2) + "|"]
            rng = np.random.default_rng(0)
            for m in methods:
                if m == BASE:
                    continue
                bs = paired_bootstrap(ev.per_sample, m, h, rng)
                md.append(f"| {m} | " + " | ".join(f"{v[0]:+.3f} [{v[1]:+.3f}, {v[2]:+.3f}]" for v in bs.values()) + " |")
            md.append("")
    md += targets(t)
    md += ["## Timing", "", "| scene | method | p | seconds (prediction and samples) |", "|---|---|---|---|"]
    for (scene, m, h), s in ev.seconds.items():
        md.append(f"| {scene} | {m} | {h} | {s:.1f} |")
    return "\n".join(md) + "\n"


def _scenes_of(th) -> list[str]:
    """The table's scenes in order, "avg" aside."""
    return [s for s in dict.fromkeys(th["scene"]) if s != "avg"]


def targets(t) -> list[str]:
    """The issue's targets for pfmap_plus, at p = 12, met or missed and by how much."""
    md = ["## Targets of the issue (pfmap_plus, p = 12)", ""]
    tt = t[t.horizon == 12]
    if "pfmap_plus" not in set(tt.method) or BASE not in set(tt.method):
        return md + ["Not measured here (needs pfmap_plus and cvm at p = 12).", ""]
    plus = tt[tt.method == "pfmap_plus"].set_index("scene")
    base = tt[tt.method == BASE].set_index("scene")
    a, f = plus.loc["avg", "min_ade_k"], plus.loc["avg", "min_fde_k"]
    ok = a <= TARGET_MIN[0] and f <= TARGET_MIN[1]
    md.append(f"- best-of-{int(plus.loc['avg', 'k'])} five-scene average {a:.3f}/{f:.3f} against <= "
              f"{TARGET_MIN[0]}/{TARGET_MIN[1]}: **{'met' if ok else 'missed'}** "
              f"({a - TARGET_MIN[0]:+.3f}/{f - TARGET_MIN[1]:+.3f} m)")
    scenes = [s for s in plus.index if s != "avg"]
    worse = [f"{s} {plus.loc[s, 'nll_kde']:.3f} vs {base.loc[s, 'nll_kde']:.3f}" for s in scenes
             if not plus.loc[s, "nll_kde"] < base.loc[s, "nll_kde"]]
    md.append(f"- nll_kde below noisy CV's on every scene: **{'met' if not worse else 'missed'}**"
              + (f" (not below on {'; '.join(worse)})" if worse else " (" + "; ".join(
                  f"{s} {plus.loc[s, 'nll_kde']:.3f} vs {base.loc[s, 'nll_kde']:.3f}" for s in scenes) + ")"))
    cg = "; ".join(f"{s} {plus.loc[s, 'col_gt']:.4f} vs {base.loc[s, 'col_gt']:.4f}" for s in [*scenes, "avg"])
    less = plus.loc["avg", "col_gt"] < base.loc["avg", "col_gt"]
    per = sum(plus.loc[s, "col_gt"] < base.loc[s, "col_gt"] for s in scenes)
    md.append(f"- col_gt below cvm's: **{'met' if less else 'missed'}** on the average, lower on {per} of "
              f"{len(scenes)} scenes (pfmap_plus vs cvm: {cg})")
    return md + [""]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--methods", default="cvm,simk,pfmap,pfmap_plus")
    ap.add_argument("--max-samples", type=int, default=None, help="even-stride subsample of larger scenes")
    ap.add_argument("--horizons", default="8,12")
    ap.add_argument("--samples", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--runs", default="/tmp/pfmap_distribution_runs",
                    help="folder of the per-method evaluations (reused unless named in --rerun)")
    ap.add_argument("--rerun", default="", help="comma list of methods evaluated again even if --runs holds them")
    args = ap.parse_args()
    methods = [m for m in args.methods.split(",") if m]
    if BASE not in methods:
        methods.insert(0, BASE)  # every comparison is against the noisy-CV baseline
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    t0 = time.perf_counter()
    horizons = [int(h) for h in args.horizons.split(",")]
    runs, reused = [], []
    for m in methods:  # one evaluation per method, kept in --runs so a rerun redoes only what changed
        path = Path(args.runs) / f"{m}_p{'-'.join(map(str, horizons))}_k{args.samples}_seed{args.seed}_max" \
            f"{args.max_samples or 'all'}.pkl"
        if m in args.rerun.split(",") or not path.exists():
            ev = evaluate([m], list(SCENES), horizons, samples=args.samples, seed=args.seed, per_sample=True,
                          max_samples=args.max_samples, progress=False)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(pickle.dumps(ev))
            print(f"{m}: evaluated in {sum(ev.seconds.values()):.0f} s of prediction", flush=True)
        else:
            reused.append(m)
        runs.append(pickle.loads(path.read_bytes()))
    ev = merged(runs)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ev.table.to_csv(out / "distribution.csv", index=False, float_format="%.4f")
    text = report(ev, args, time.perf_counter() - t0, load, reused)
    md = out / "distribution.md"
    md.write_text(keep_sections(md, text))  # experiments/sampling_cost.py's section survives
    print(text)


if __name__ == "__main__":
    main()
