"""Issue 24's report: results/site.md (+ site_test.csv, site_noise.csv, site_gc.csv).

1. **Test splits, read once**, through ``harness.evaluate.evaluate`` (what ``pfmap evaluate``
   runs), sgan protocol, p = 8 and 12 (``HORIZONS``), every window (``TEST_MAX`` None), per
   scene and the five-scene average: cvm, linear, kinematic, pfmap, ``pfmap_plus (last)`` (``--set velocity=last``: the
   speed model on the last displacement, pfmap_plus before this issue) and ``pfmap_plus``
   (its default: the velocity of ``methods/velocity_table.py``, chosen on validation with
   synthetic noise, ``experiments/tracker_noise.py``); ``col_gt``; win counts; paired block
   bootstrap 95% intervals of pfmap_plus against pfmap_plus (last) and against cvm.
2. **Tracker noise on test**: Gaussian noise of sigma = 0.05 and 0.1 m on every position of
   the test files (``evaluate(noise=...)``: one draw per row, scored against the clean
   futures), p = 12, every window (``NOISE_MAX`` None), the methods of 1 less pfmap.
3. **Grand Central** (at most ``GC_MAX`` windows) (``data.gc``; never used to choose anything), p = 12: the same methods
   less pfmap, POOLED rows (no scene), clean and at both noise levels.

Scene memory (issue item 2) is not wired into the model yet, so no memory rows are reported.
Run: ``nice python experiments/site_report.py``.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent))

from motion_report import bootstrap  # noqa: E402

from pfmap_jax import methods  # noqa: E402
from pfmap_jax.data.gc import grand_central_batch, grand_central_tracks  # noqa: E402
from pfmap_jax.data.readers import SCENES  # noqa: E402
from pfmap_jax.data.windows import WindowConfig  # noqa: E402
from pfmap_jax.harness.evaluate import evaluate, world_future  # noqa: E402
from pfmap_jax.harness.metrics import summarize  # noqa: E402
from pfmap_jax.harness.noise import noisy_frame  # noqa: E402

OUT = Path(__file__).resolve().parents[1] / "results"
# None: every window of the split (an int: an even-stride subsample, said in the report)
HORIZONS, SIGMAS, TEST_MAX, NOISE_MAX, GC_MAX, SEED = [8, 12], [0.05, 0.1], None, None, 3000, 0
LAST = (("velocity", "last"),)
BASE = ["cvm", "linear", "kinematic", "pfmap", "pfmap_plus"]
NAMES = ["cvm", "linear", "kinematic", "pfmap", "pfmap_plus (last)", "pfmap_plus"]


def fmt(a, f) -> str:
    return f"{a:.3f}/{f:.3f}"


def run(methods_, horizons, noise=0.0, options=(), max_samples=None):
    return evaluate(methods_, list(SCENES), horizons, options=options, progress=False, per_sample=True,
                    noise=noise, max_samples=max_samples)


def merged(ev_new, ev_last):
    """Tables and per-window rows of both runs, the old speed model as ``pfmap_plus (last)``."""
    old_t = ev_last.table[ev_last.table.method == "pfmap_plus"].assign(method="pfmap_plus (last)")
    old_p = ev_last.per_sample[ev_last.per_sample.method == "pfmap_plus"].assign(method="pfmap_plus (last)")
    return pd.concat([ev_new.table, old_t]), pd.concat([ev_new.per_sample, old_p])


def rows(ps, scene, method, h):
    r = ps[(ps.scene == scene) & (ps.method == method) & (ps.horizon == h)]
    return r


def table(t, h, names, ref="cvm"):
    md = ["| method | " + " | ".join(SCENES) + " | mean | col_gt (mean) | wins vs " + ref + " (ADE, FDE) |",
          "|---|" + "---|" * (len(SCENES) + 3)]
    c = t[(t.method == ref) & (t.horizon == h)].set_index("scene")
    for m in names:
        r = t[(t.method == m) & (t.horizon == h)].set_index("scene")
        wins = "–" if m == ref else (f"{int((r.loc[list(SCENES), 'ade'] < c.loc[list(SCENES), 'ade']).sum())}, "
                                     f"{int((r.loc[list(SCENES), 'fde'] < c.loc[list(SCENES), 'fde']).sum())}")
        md.append(f"| {m} | " + " | ".join(fmt(r.loc[s, "ade"], r.loc[s, "fde"]) for s in [*SCENES, "avg"])
                  + f" | {r.loc['avg', 'col_gt']:.4f} | {wins} |")
    return md


def boot_table(ps, h, a_name, b_name, rng):
    md = [f"| p | scene | ΔADE [95%] | ΔFDE [95%] |", "|---|---|---|---|"]
    boots = {"ade": [], "fde": []}
    means = {"ade": [], "fde": []}
    for s in SCENES:
        a, b = rows(ps, s, a_name, h), rows(ps, s, b_name, h)
        assert (a.frame.to_numpy() == b.frame.to_numpy()).all() and (a.agent_id.to_numpy() == b.agent_id.to_numpy()).all()
        groups = (a.sequence.astype(str) + ":" + a.frame.astype(str)).to_numpy()
        cells = []
        for k in ("ade", "fde"):
            d = a[k].to_numpy() - b[k].to_numpy()
            bb = bootstrap(d, groups, rng)
            boots[k].append(bb)
            means[k].append(d.mean())
            lo, hi = np.percentile(bb, [2.5, 97.5])
            cells.append(f"{d.mean():+.3f} [{lo:+.3f}, {hi:+.3f}]")
        md.append(f"| {h} | {s} | {cells[0]} | {cells[1]} |")
    cells = []
    for k in ("ade", "fde"):
        lo, hi = np.percentile(np.mean(boots[k], axis=0), [2.5, 97.5])
        cells.append(f"**{np.mean(means[k]):+.3f} [{lo:+.3f}, {hi:+.3f}]**")
    md.append(f"| {h} | five-scene mean | {cells[0]} | {cells[1]} |")
    return md


def gc_section():
    tracks = grand_central_tracks()
    window = WindowConfig(pred_len=12)
    clean = grand_central_batch(window, tracks=tracks, max_samples=GC_MAX)
    truth = world_future(clean)
    out = []
    for sigma in [0.0, *SIGMAS]:
        b = clean if sigma == 0 else grand_central_batch(window, tracks=noisy_frame(tracks, sigma, 24 + int(sigma * 100)),
                                                          max_samples=GC_MAX)
        assert (b.agent_id == clean.agent_id).all() and (b.start_frame == clean.start_frame).all()
        for name, (m, opts) in {"cvm": ("cvm", ()), "linear": ("linear", ()), "kinematic": ("kinematic", ()),
                                "pfmap_plus (last)": ("pfmap_plus", LAST), "pfmap_plus": ("pfmap_plus", ())}.items():
            pred = methods.make(m, methods.Context(window=window, options=opts))(b)
            out.append({"sigma": sigma, "method": name, **summarize(pred, truth)})
            print("gc", sigma, name, out[-1]["ade"], out[-1]["fde"], flush=True)
    return pd.DataFrame(out)


def main():
    t0 = time.perf_counter()
    rng = np.random.default_rng(SEED)
    ev = run(BASE, HORIZONS, max_samples=TEST_MAX)
    ev_last = run(["pfmap_plus", "kinematic"], HORIZONS, options=LAST, max_samples=TEST_MAX)
    print(f"test clean {time.perf_counter() - t0:.0f}s", flush=True)
    t, ps = merged(ev, ev_last)
    kin_last = ev_last.table[ev_last.table.method == "kinematic"].assign(method="kinematic (last)")
    t = pd.concat([t, kin_last])
    noisy = {}
    for sg in SIGMAS:
        a = run(["cvm", "linear", "kinematic", "pfmap_plus"], [12], noise=sg, max_samples=NOISE_MAX)
        b = run(["pfmap_plus"], [12], noise=sg, options=LAST, max_samples=NOISE_MAX)
        noisy[sg] = merged(a, b) + (a,)
        print(f"test sigma={sg} {time.perf_counter() - t0:.0f}s", flush=True)
    gc = gc_section()
    OUT.mkdir(exist_ok=True)
    t.to_csv(OUT / "site_test.csv", index=False, float_format="%.5f")
    pd.concat([nt.assign(sigma=sg) for sg, (nt, _, _) in noisy.items()]).to_csv(
        OUT / "site_noise.csv", index=False, float_format="%.5f")
    gc.to_csv(OUT / "site_gc.csv", index=False, float_format="%.5f")

    md = ["# Robust to the tracker (issue 24): pfmap_plus's velocity estimator on test, under noise and on "
          "Grand Central", "",
          f"Written by `experiments/site_report.py` ({{secs}} s wall, one process on the shared 2-core CPU). "
          "ADE/FDE in metres, sgan protocol. `pfmap_plus` is the shipped default (adaptive least-squares velocity, "
          "`methods/velocity_table.py`, chosen on the validation splits with synthetic noise: "
          "`results/tracker_noise.md`); `pfmap_plus (last)` is `--set velocity=last`, the model before. "
          "Scene memory (item 2) is not part of the model yet: no memory rows.", "",
          "## 1. Test splits (read once, `evaluate`)", ""]
    for h in HORIZONS:
        md += [f"### p = {h}", ""] + table(t, h, NAMES + ["kinematic (last)"]) + [""]
    md += [f"Windows per scene ({'all' if TEST_MAX is None else f'at most {TEST_MAX} by even stride'}): " + ", ".join(f"{s} p={h}: {n}" for (s, h), n in sorted(ev.samples.items())), ""]
    for ref in ("pfmap_plus (last)", "cvm"):
        md += [f"### pfmap_plus − {ref}, paired block bootstrap (95%, blocks = (file, start frame))", ""]
        for h in HORIZONS:
            md += boot_table(ps, h, "pfmap_plus", ref, rng)[(0 if h == HORIZONS[0] else 2):]
        md.append("")
    md += ["## 2. Tracker noise on the test files (every position, scored against the clean futures), p = 12", "",
           f"Windows ({'all' if NOISE_MAX is None else f'at most {NOISE_MAX} by even stride'}): "
           + ", ".join(f"{s}: {n}" for (s, h), n in sorted(noisy[SIGMAS[0]][2].samples.items())), ""]
    for sg, (nt, nps, _) in noisy.items():
        md += [f"### sigma = {sg} m", ""] + table(nt, 12, ["cvm", "linear", "kinematic", "pfmap_plus (last)",
                                                               "pfmap_plus"], ref="linear") + [""]
        md += ["pfmap_plus − linear, paired block bootstrap:", ""] + boot_table(nps, 12, "pfmap_plus", "linear", rng)
        md += [""]
    md += ["## 3. Grand Central, p = 12 (cross-site check, never used to choose anything)", "",
           "1.25 Hz resampled to 0.4 s (`pfmap_jax/data/gc.py`), sgan windows in every 4th block of 500 steps, at "
           f"most {GC_MAX} windows by stride; POOLED rows (no scene); noise on every position of the resampled tracks, "
           "scored against the clean ones.", "",
           "| method | " + " | ".join(f"sigma = {s:g}" for s in [0.0, *SIGMAS]) + " |", "|---|---|---|---|"]
    for m in gc.method.unique():
        r = gc[gc.method == m].set_index("sigma")
        md.append(f"| {m} | " + " | ".join(fmt(r.loc[s, "ade"], r.loc[s, "fde"]) for s in [0.0, *SIGMAS]) + " |")
    md.append(f"\nn = {int(gc.n.iloc[0])} windows.")
    text = "\n".join(md).replace("{secs}", f"{time.perf_counter() - t0:.0f}") + "\n"
    (OUT / "site.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
