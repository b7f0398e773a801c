"""Paper weights against tuned weights on the five leave-one-out test sets (issue 5).

Per scene and horizon: ``tune.fit`` on the scene's training split (early-stopped on its
validation split, test never read), then ``evaluate(["pfmap"], [scene], [h], params=...)``
on its test split, against the paper's weights. Plus one set of weights tuned on all five
training splits together (pooled) and evaluated on every test scene -- NOT leakage-free:
the union of the training splits holds the training portion of every sequence, and each
test file contains its sequence's training portion (``all/biwi_eth.txt`` includes
``train/biwi_eth_train.txt``).

Writes results/tuning/<scene>_p<h>.json (+ _loss.png), results/tuning.csv (metrics),
results/tuning_params.csv (tuned values) and results/tuning.md.

    python experiments/tune_all.py [--horizons 12] [--steps 150]
    python experiments/tune_all.py --horizons 8 --keep   # adds p = 8, keeps the p = 12 rows
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from pfmap_jax import tune as T
from pfmap_jax.data.readers import SCENES
from pfmap_jax.harness.evaluate import evaluate
from pfmap_jax.harness.fit_report import write_fit
from pfmap_jax.params import default_params

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results"
SHOWN = ("w0", "cand_w", "nbr_scale", "nbr_decay", "dest_w", "mu", "nu", "eta", "cost_scale")


def _values(params, n_cand: int = 3) -> dict:
    out = {}
    for name in SHOWN:
        v = np.asarray(getattr(params, name))
        if name == "cand_w":
            out.update({f"cand_w{i + 1}": float(v[i]) for i in range(n_cand)})
        elif name == "dest_w":
            out.update({f"ws{i + 1}": float(v[i]) for i in range(n_cand)})
            out["wcs"] = float(v[-1])
        else:
            out[name] = float(v)
    return out


def _metrics(params_path, scenes, h) -> dict:
    ev = evaluate(["pfmap"], list(scenes), [h], params=None if params_path is None else str(params_path),
                  progress=False)
    t = ev.table[ev.table.scene != "avg"]
    return {r.scene: (r.n, r.ade, r.fde) for r in t.itertuples()}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--horizons", default="12")
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--n-train", type=int, default=2000)
    ap.add_argument("--n-val", type=int, default=1000)
    ap.add_argument("--scenes", default=",".join(SCENES))
    ap.add_argument("--no-pooled", action="store_true")
    ap.add_argument("--keep", action="store_true",
                    help="keep the results of an earlier run for the horizons not run now")
    ap.add_argument("--report-only", action="store_true",
                    help="rebuild results/tuning.md from the CSVs of earlier runs (no fitting)")
    args = ap.parse_args(argv)
    if args.report_only:
        tcfg = T.TuneConfig(steps=args.steps, n_train=args.n_train, n_val=args.n_val, eval_every=15)
        table = pd.read_csv(OUT / "tuning.csv").sort_values("horizon", ascending=False, kind="stable")
        (OUT / "tuning.md").write_text(report(table, pd.read_csv(OUT / "tuning_params.csv"),
                                              pd.read_csv(OUT / "tuning_fits.csv"), tcfg, _minutes(True)))
        print((OUT / "tuning.md").read_text())
        return
    scenes = [s for s in args.scenes.split(",") if s]
    tcfg = T.TuneConfig(steps=args.steps, n_train=args.n_train, n_val=args.n_val, eval_every=15)
    (OUT / "tuning").mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()
    rows, vals, fits = [], [], []
    for h in [int(x) for x in args.horizons.split(",")]:
        t0 = time.perf_counter()
        paper = _metrics(None, scenes, h)
        t_paper = time.perf_counter() - t0
        vals.append({"weights": "paper", "horizon": h, **_values(default_params())})
        for s in scenes:
            print(f"[{time.perf_counter() - t_all:6.0f}s] fit {s} p={h}", file=sys.stderr, flush=True)
            res = T.fit(s, h, tcfg=tcfg, progress=False)
            path, _ = write_fit(res, OUT / "tuning" / f"{s}_p{h}.json")
            t0 = time.perf_counter()
            tuned = _metrics(path, [s], h)[s]
            fits.append({**{k: v for k, v in res.meta.items() if k not in ("tune", "reparametrisation")},
                         "test_seconds": time.perf_counter() - t0})
            vals.append({"weights": f"tuned:{s}", "horizon": h, **_values(res.params)})
            n, a, f = paper[s]
            rows.append({"scene": s, "horizon": h, "n": n, "paper_ade": a, "paper_fde": f,
                         "tuned_ade": tuned[1], "tuned_fde": tuned[2]})
        if not args.no_pooled:
            print(f"[{time.perf_counter() - t_all:6.0f}s] fit pooled p={h}", file=sys.stderr, flush=True)
            res = T.fit(T.POOLED, h, tcfg=tcfg, progress=False)
            path, _ = write_fit(res, OUT / "tuning" / f"pooled_p{h}.json")
            pooled = _metrics(path, scenes, h)
            fits.append({**{k: v for k, v in res.meta.items() if k not in ("tune", "reparametrisation")},
                         "test_seconds": float("nan")})
            vals.append({"weights": "tuned:pooled", "horizon": h, **_values(res.params)})
            for r in rows:
                if r["horizon"] == h:
                    r["pooled_ade"], r["pooled_fde"] = pooled[r["scene"]][1], pooled[r["scene"]][2]
        print(f"[{time.perf_counter() - t_all:6.0f}s] p={h} done (paper eval {t_paper:.0f}s)", file=sys.stderr)

    done = sorted({int(x) for x in args.horizons.split(",")})
    df = _merge(pd.DataFrame(rows), "tuning.csv", done, args.keep)
    df = df[df.scene != "avg"]
    avg = df.groupby("horizon", as_index=False).mean(numeric_only=True).assign(scene="avg")
    avg["n"] = df.groupby("horizon")["n"].sum().values
    table = pd.concat([df, avg[df.columns]], ignore_index=True).sort_values("horizon", ascending=False, kind="stable")
    table.to_csv(OUT / "tuning.csv", index=False, float_format="%.6f")
    vals_df = _merge(pd.DataFrame(vals), "tuning_params.csv", done, args.keep)
    vals_df.to_csv(OUT / "tuning_params.csv", index=False, float_format="%.6f")
    fits_df = _merge(pd.DataFrame(fits), "tuning_fits.csv", done, args.keep)
    fits_df.to_csv(OUT / "tuning_fits.csv", index=False, float_format="%.6f")
    minutes = {**_minutes(args.keep), **{h: (time.perf_counter() - t_all) / 60 for h in done}}
    pd.Series(minutes, name="minutes").rename_axis("horizons").to_csv(OUT / "tuning_minutes.csv")
    (OUT / "tuning.md").write_text(report(table, vals_df, fits_df, tcfg, minutes))
    print((OUT / "tuning.md").read_text())


def _merge(new: pd.DataFrame, name: str, done: list, keep: bool) -> pd.DataFrame:
    """With --keep: the rows of an earlier run of this script for the other horizons, then ours."""
    path = OUT / name
    if not keep or not path.is_file():
        return new
    old = pd.read_csv(path)
    return pd.concat([old[~old.horizon.isin(done)], new], ignore_index=True)


def _minutes(keep: bool) -> dict:
    path = OUT / "tuning_minutes.csv"
    if not keep or not path.is_file():
        return {}
    s = pd.read_csv(path)
    return dict(zip(s.horizons.astype(str), s.minutes))


TIE = 5e-4  # metres: closer than this to the paper's figure counts as a tie


def _count(tuned, paper) -> str:
    d = np.asarray(tuned) - np.asarray(paper)
    return f"lower on {int((d < -TIE).sum())}, tied on {int((abs(d) <= TIE).sum())}, higher on {int((d > TIE).sum())}"


def _fmt(x, d=3):
    return "" if x is None or (isinstance(x, float) and np.isnan(x)) else f"{x:.{d}f}"


def report(table, vals, fits, tcfg, minutes: dict) -> str:
    lines = ["# Tuned weights against the paper's (issue 5)", "",
             "Generated by `python experiments/tune_all.py`; every number below comes from that run.", "",
             "**Setup.** `pfmap_jax.tune.fit` per scene: Adam (lr "
             f"{tcfg.lr} in raw units) on the soft relaxation (soft Bellman-Ford + expected walk, tau = {tcfg.tau}, "
             f"{tcfg.n_iter} sweeps), loss = mean soft ADE (agent frame) over minibatches of {tcfg.batch_size} "
             f"from {tcfg.n_train} subsampled training-split windows, at most {tcfg.steps} steps; candidates "
             f"precomputed leave-one-file-out (exclude = {tcfg.exclude!r}: a query is matched only against the "
             "other training sequences, the test-time condition). Every "
             f"{tcfg.eval_every} steps (and at step 0 = paper weights) the hard model is scored on {tcfg.n_val} "
             "validation-split windows (candidates under the same rule); the best validation ADE is kept "
             f"(patience {tcfg.patience} evaluations). The test split is read only by `evaluate` afterwards. "
             "Reparametrisation: w0 = 5 r; cand_w, nbr_scale, dest_w, mu, nu, cost_scale = exp(r); "
             "eta = -exp(r); nbr_decay = sigmoid(r).", "",
             "Test split, `evaluate([\"pfmap\"], [scene], [h], params=...)`, ADE/FDE in metres "
             "(pooled = one set tuned on the five training splits together; see the caveat below):", ""]
    has_pooled = "pooled_ade" in table.columns
    head = "| scene | p | n | paper ADE | paper FDE | tuned ADE | tuned FDE |" + (" pooled ADE | pooled FDE |" if has_pooled else "")
    lines += [head, "|" + "---|" * (head.count("|") - 1)]
    for r in table.itertuples():
        cells = [r.scene, str(r.horizon), str(int(r.n)), _fmt(r.paper_ade), _fmt(r.paper_fde),
                 _fmt(r.tuned_ade), _fmt(r.tuned_fde)]
        if has_pooled:
            cells += [_fmt(r.pooled_ade), _fmt(r.pooled_fde)]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    for h, g in table.groupby("horizon"):
        per = g[g.scene != "avg"]
        av = g[g.scene == "avg"].iloc[0]
        verdict = "beats" if av.tuned_ade < av.paper_ade - TIE else "does not beat"
        lines.append(
            f"**p = {h}: per-scene tuning {verdict} the paper's weights on the five-scene average ADE "
            f"({_fmt(av.tuned_ade)} vs {_fmt(av.paper_ade)}; FDE {_fmt(av.tuned_fde)} vs {_fmt(av.paper_fde)}). "
            f"ADE {_count(per.tuned_ade, per.paper_ade)}; FDE {_count(per.tuned_fde, per.paper_fde)} "
            f"(of {len(per)} scenes).**")
        if has_pooled:
            lines.append(f"Pooled weights: average ADE/FDE {_fmt(av.pooled_ade)}/{_fmt(av.pooled_fde)}; ADE "
                         f"{_count(per.pooled_ade, per.paper_ade)}; FDE {_count(per.pooled_fde, per.paper_fde)}.")
        lines.append("")
    lines += ["Fits (validation = hard ADE/FDE on the validation subsample; seconds of the fit including "
              "data preparation, and of the tuned test evaluation):", "",
              "| weights | p | best step | steps run | val ADE paper -> tuned | val FDE paper -> tuned | fit s | test s |",
              "|---|---|---|---|---|---|---|---|"]
    for r in fits.itertuples():
        lines.append(f"| {r.scene} | {r.horizon} | {r.best_step} | {r.steps_run} | {_fmt(r.paper_val_ade)} -> "
                     f"{_fmt(r.val_ade)} | {_fmt(r.paper_val_fde)} -> {_fmt(r.val_fde)} | {r.seconds:.0f} | "
                     f"{_fmt(r.test_seconds, 0)} |")
    lines += ["", "Tuned values (ws = eq. 14 candidate weights, wcs = constant-speed weight; eq. 14 is "
              "normalised, so only the ratios of ws1..ws3, wcs matter):", ""]
    cols = [c for c in vals.columns if c not in ("weights", "horizon")]
    lines += ["| weights | p | " + " | ".join(cols) + " |", "|" + "---|" * (len(cols) + 2)]
    for r in vals.itertuples(index=False):
        d = r._asdict()
        lines.append(f"| {d['weights']} | {d['horizon']} | " + " | ".join(_fmt(d[c], 3) for c in cols) + " |")
    lines += ["", "Caveats:",
              "- The pooled weights were fitted on the training portion of every sequence, and each test "
              "file contains its sequence's training portion: the pooled row is not a leakage-free result "
              "for any scene (14 numbers were fitted, so the leak is small, but it is there).",
              "- Validation and training use subsamples; the tuned weights are the best on the validation "
              "subsample, which includes step 0 (the paper's weights), so a fit that never helps returns them "
              "(best step 0: the tuned row is the paper's model, a tie up to float rounding; ties are "
              f"differences under {TIE * 1000:.1f} mm).",
              "- Wall time of the runs (development machine, 2 CPU cores shared with other work): "
              + ", ".join(f"p = {h}: {m:.1f} min" for h, m in minutes.items()) + ".", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
