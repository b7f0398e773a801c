"""Issue 24's report: results/site.md (+ site_test.csv, site_noise.csv, site_gc.csv, site_val.csv,
site_gc_memory.csv, site_cost.csv).

Order: everything that reads validation or Grand Central first (sections 4-6), the test splits
last, each read once (sections 1-2).

1. **Test splits, read once**, through ``harness.evaluate.evaluate`` (what ``pfmap evaluate``
   runs), sgan protocol, p = 8 and 12 (``HORIZONS``), every window (``TEST_MAX`` None), per
   scene and the five-scene average: cvm, linear, kinematic, pfmap, ``pfmap_plus (last)`` (``--set velocity=last``: the
   speed model on the last displacement, pfmap_plus before this issue) and ``pfmap_plus``
   (its default: the velocity of ``methods/velocity_table.py``, chosen on validation with
   synthetic noise, ``experiments/tracker_noise.py``) and ``pfmap_plus + memory``
   (``evaluate --memory auto``: each scene's same-site training files, the weights of
   ``methods.plus.MEMORY_LOSO``, ``experiments/select_memory.py``); ``col_gt``; win counts;
   paired block bootstrap 95% intervals of pfmap_plus against pfmap_plus (last) and against
   cvm, of pfmap_plus + memory against pfmap_plus and against cvm.
2. **Tracker noise on test**: Gaussian noise of sigma = 0.05 and 0.1 m on every position of
   the test files (``evaluate(noise=...)``: one draw per row, scored against the clean
   futures), p = 12, every window (``NOISE_MAX`` None), the methods of 1 less pfmap (the
   memory's files noisy too).
3. **Grand Central** (at most ``GC_MAX`` windows) (``data.gc``; never used to choose anything), p = 12: the same methods
   less pfmap, POOLED rows (no scene), clean and at both noise levels.
4. **Validation ablation of the memory** (zara1's and zara2's zara validation files, each with
   its leave-one-file-out memory, ``select_memory``), p = 12, sigma 0, 0.05, 0.1: without
   memory, with it, each layer off (direction: the goal and lane terms; density), each term
   off, and the robust velocity off (``velocity=last``) with and without memory.
5. **Grand Central, temporal split**: memory from the tracks of the first half of its frames,
   scored on the windows of the second half: without memory, with the memory's self-check
   weights (``harness.memory.self_check``, the rule of a user's site), and with zara1's
   validated row (a what-if, not a choice).
6. **Cost per query** with and without memory, one process, the same windows.
Run: ``nice python experiments/site_report.py``.
"""
from __future__ import annotations

import pickle
import sys
import tempfile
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
from pfmap_jax.harness.memory import self_check  # noqa: E402
from pfmap_jax.maps.memory import build_layers  # noqa: E402
from pfmap_jax.data.sites import memory_files  # noqa: E402
from pfmap_jax.data.readers import file_stem, split_files  # noqa: E402
from pfmap_jax.methods.plus import MEMORY_KEYS, MEMORY_LOSO  # noqa: E402
from select_memory import memory_of, val_file  # noqa: E402

OUT = Path(__file__).resolve().parents[1] / "results"
# None: every window of the split (an int: an even-stride subsample, said in the report)
HORIZONS, SIGMAS, TEST_MAX, NOISE_MAX, GC_MAX, SEED = [8, 12], [0.05, 0.1], None, None, 3000, 0
LAST = (("velocity", "last"),)
BASE = ["cvm", "linear", "kinematic", "pfmap", "pfmap_plus"]
NAMES = ["cvm", "linear", "kinematic", "pfmap", "pfmap_plus (last)", "pfmap_plus", "pfmap_plus + memory"]
MEM = "pfmap_plus + memory"
STATE = Path(tempfile.gettempdir()) / "pfmap_site_report_state.pkl"
VAL_SCENES = ("zara1", "zara2")
ZARA1_ROW = tuple(MEMORY_LOSO["zara1"].items())


def fmt(a, f) -> str:
    return f"{a:.3f}/{f:.3f}"


def run(methods_, horizons, noise=0.0, options=(), max_samples=None, memory="none"):
    return evaluate(methods_, list(SCENES), horizons, options=options, progress=False, per_sample=True,
                    noise=noise, max_samples=max_samples, memory=memory)


def merged(ev_new, ev_last, ev_mem):
    """Tables and per-window rows of the three runs, the old speed model as ``pfmap_plus (last)``,
    the memory's as ``pfmap_plus + memory``."""
    old_t = ev_last.table[ev_last.table.method == "pfmap_plus"].assign(method="pfmap_plus (last)")
    old_p = ev_last.per_sample[ev_last.per_sample.method == "pfmap_plus"].assign(method="pfmap_plus (last)")
    mem_t = ev_mem.table[ev_mem.table.method == "pfmap_plus"].assign(method=MEM)
    mem_p = ev_mem.per_sample[ev_mem.per_sample.method == "pfmap_plus"].assign(method=MEM)
    return pd.concat([ev_new.table, old_t, mem_t]), pd.concat([ev_new.per_sample, old_p, mem_p])


ABLATION = {  # name -> (memory given, options)
    "pfmap_plus (no memory)": (False, ()),
    "pfmap_plus + memory": (True, ()),
    "direction layer off (goal and lane terms 0)": (True, (("memory_goal_w", 0), ("memory_w", 0))),
    "goal term off": (True, (("memory_goal_w", 0),)),
    "lane term off": (True, (("memory_w", 0),)),
    "density layer off": (True, (("memory_density_w", 0),)),
    "robust velocity off (velocity=last), memory": (True, (("velocity", "last"),)),
    "robust velocity off (velocity=last), no memory": (False, (("velocity", "last"),)),
}


def val_section():
    """Section 4's rows: per scene, file, sigma and ablation row."""
    window, out = WindowConfig(pred_len=12), []
    for scene in VAL_SCENES:
        mf = memory_files(scene, "val")
        for path in split_files(scene, "val"):
            stem = file_stem(path)
            if not mf[stem] or not stem.startswith("crowds_zara"):
                continue
            for sigma in [0.0, *SIGMAS]:
                batch, truth = val_file(path, sigma, window)
                mem = memory_of(mf[stem], sigma)
                for name, (given, opts) in ABLATION.items():
                    ctx = methods.Context(window=window, scene=scene, memory=mem if given else None, options=opts)
                    e = np.linalg.norm(np.asarray(methods.make("pfmap_plus", ctx)(batch)) - truth, axis=-1)
                    out.append({"scene": scene, "file": stem, "sigma": sigma, "row": name, "n": batch.size,
                                "ade": e.mean(), "fde": e[:, -1].mean()})
            print("val", scene, stem, flush=True)
    return pd.DataFrame(out)


def gc_memory_section():
    """Section 5: memory of the first half of Grand Central's frames, windows of the second half."""
    tracks = grand_central_tracks()
    window = WindowConfig(pred_len=12)
    cut = np.median(np.unique(tracks.frame))
    first, second = tracks[tracks.frame < cut], tracks[tracks.frame >= cut]
    batch = grand_central_batch(window, tracks=second, max_samples=GC_MAX)
    truth = world_future(batch)
    mem = build_layers([first], 1)
    pairs, note = self_check([first], [1], window)
    out = []
    rows_ = {"cvm": ("cvm", None, ()), "linear": ("linear", None, ()), "kinematic": ("kinematic", None, ()),
             "pfmap_plus (no memory)": ("pfmap_plus", None, ()),
             "pfmap_plus + memory (self-check weights)": ("pfmap_plus", mem, pairs),
             "pfmap_plus + memory (zara1's validated row, what-if)": ("pfmap_plus", mem, ZARA1_ROW)}
    for name, (m, memory, opts) in rows_.items():
        pred = methods.make(m, methods.Context(window=window, memory=memory, options=opts))(batch)
        out.append({"method": name, **summarize(pred, truth)})
        print("gc memory", name, out[-1]["ade"], out[-1]["fde"], flush=True)
    return pd.DataFrame(out), note, int(len(first)), int(cut)


def cost_section(repeats=3):
    """Section 6: seconds per query of pfmap_plus without and with memory (zara1's row, every
    term on), the same zara validation windows, one process, best of ``repeats`` after a warm-up."""
    window = WindowConfig(pred_len=12)
    path = next(p for p in split_files("zara1", "val") if file_stem(p) == "crowds_zara02")
    batch, _ = val_file(path, 0.0, window)
    mem = memory_of(memory_files("zara1", "val")["crowds_zara02"], 0.0)
    out = []
    for name, memory in (("without memory", None), ("with memory", mem)):
        pred = methods.make("pfmap_plus", methods.Context(window=window, scene="zara1", memory=memory))
        pred(batch)  # compile
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            pred(batch)
            times.append(time.perf_counter() - t)
        out.append({"run": name, "queries": batch.size, "seconds": min(times), "ms_per_query": 1e3 * min(times) / batch.size})
    return pd.DataFrame(out)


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


def val_table(val):
    md = ["| row | " + " | ".join(f"{s} σ={sg:g}" for s in VAL_SCENES for sg in [0.0, *SIGMAS]) + " |",
          "|---|" + "---|" * (len(VAL_SCENES) * (1 + len(SIGMAS)))]
    for name in ABLATION:
        cells = []
        for s in VAL_SCENES:
            for sg in [0.0, *SIGMAS]:
                r = val[(val.scene == s) & (val.sigma == sg) & (val.row == name)]
                cells.append(fmt(np.average(r.ade, weights=r.n), np.average(r.fde, weights=r.n)))
        md.append(f"| {name} | " + " | ".join(cells) + " |")
    return md


def main():
    t0 = time.perf_counter()
    rng = np.random.default_rng(SEED)
    val = val_section()
    print(f"val {time.perf_counter() - t0:.0f}s", flush=True)
    cost = cost_section()
    gcm, gc_note, gc_points, gc_cut = gc_memory_section()
    gc = gc_section()
    print(f"gc {time.perf_counter() - t0:.0f}s", flush=True)
    # the test splits, read once from here on
    ev = run(BASE, HORIZONS, max_samples=TEST_MAX)
    ev_last = run(["pfmap_plus", "kinematic"], HORIZONS, options=LAST, max_samples=TEST_MAX)
    ev_mem = run(["pfmap_plus"], HORIZONS, max_samples=TEST_MAX, memory="auto")
    print(f"test clean {time.perf_counter() - t0:.0f}s", flush=True)
    t, ps = merged(ev, ev_last, ev_mem)
    kin_last = ev_last.table[ev_last.table.method == "kinematic"].assign(method="kinematic (last)")
    t = pd.concat([t, kin_last])
    noisy = {}
    for sg in SIGMAS:
        a = run(["cvm", "linear", "kinematic", "pfmap_plus"], [12], noise=sg, max_samples=NOISE_MAX)
        b = run(["pfmap_plus"], [12], noise=sg, options=LAST, max_samples=NOISE_MAX)
        c = run(["pfmap_plus"], [12], noise=sg, max_samples=NOISE_MAX, memory="auto")
        noisy[sg] = merged(a, b, c) + (a,)
        print(f"test sigma={sg} {time.perf_counter() - t0:.0f}s", flush=True)
    OUT.mkdir(exist_ok=True)
    val.to_csv(OUT / "site_val.csv", index=False, float_format="%.5f")
    gcm.to_csv(OUT / "site_gc_memory.csv", index=False, float_format="%.5f")
    cost.to_csv(OUT / "site_cost.csv", index=False, float_format="%.6f")
    state = dict(t=t, ps=ps, noisy=noisy, val=val, gcm=gcm, gc_note=gc_note, gc_points=gc_points, gc_cut=gc_cut,
                 gc=gc, cost=cost, samples=ev.samples, secs=time.perf_counter() - t0)
    with open(STATE, "wb") as fh:  # the computed rows, so that a failing text below is fixed without a rerun
        pickle.dump(state, fh)
    render(state)


def render(state):
    """results/site.md from the computed rows (``main``'s, or ``--render``: the last run's pickle)."""
    g = state
    t, ps, noisy, val, gcm, gc, cost = g["t"], g["ps"], g["noisy"], g["val"], g["gcm"], g["gc"], g["cost"]
    gc_note, gc_points, gc_cut = g["gc_note"], g["gc_points"], g["gc_cut"]
    rng = np.random.default_rng(SEED)
    t.to_csv(OUT / "site_test.csv", index=False, float_format="%.5f")
    pd.concat([nt.assign(sigma=sg) for sg, (nt, _, _) in noisy.items()]).to_csv(
        OUT / "site_noise.csv", index=False, float_format="%.5f")
    gc.to_csv(OUT / "site_gc.csv", index=False, float_format="%.5f")

    md = ["# A map that learns the site, robust to the tracker (issue 24): pfmap_plus's velocity estimator and "
          "scene memory on test, under noise and on Grand Central", "",
          f"Written by `experiments/site_report.py` ({{secs}} s wall, one process on the shared 2-core CPU). "
          "ADE/FDE in metres, sgan protocol. `pfmap_plus` is the shipped default (adaptive least-squares velocity, "
          "`methods/velocity_table.py`, chosen on the validation splits with synthetic noise: "
          "`results/tracker_noise.md`); `pfmap_plus (last)` is `--set velocity=last`, the model before; "
          "`pfmap_plus + memory` is `pfmap evaluate --memory auto` (each scene's same-site training files; weights "
          "chosen on validation leave-one-file-out, `results/memory_selection.md`: zara1 and zara2 have a memory "
          "with non-zero weights; univ's memory has no validation and eth/hotel none, so their rows equal "
          "pfmap_plus). `evaluate`'s default is `--memory none` (table2 unchanged).", "",
          "## 1. Test splits (read once, `evaluate`)", ""]
    for h in HORIZONS:
        md += [f"### p = {h}", ""] + table(t, h, NAMES + ["kinematic (last)"]) + [""]
    md += [f"Windows per scene ({'all' if TEST_MAX is None else f'at most {TEST_MAX} by even stride'}): " + ", ".join(f"{s} p={h}: {n}" for (s, h), n in sorted(g["samples"].items())), ""]
    for a_name, ref in (("pfmap_plus", "pfmap_plus (last)"), ("pfmap_plus", "cvm"), (MEM, "pfmap_plus"),
                        (MEM, "cvm")):
        md += [f"### {a_name} − {ref}, paired block bootstrap (95%, blocks = (file, start frame))", ""]
        for h in HORIZONS:
            md += boot_table(ps, h, a_name, ref, rng)[(0 if h == HORIZONS[0] else 2):]
        md.append("")
    md += ["## 2. Tracker noise on the test files (every position, scored against the clean futures), p = 12", "",
           f"Windows ({'all' if NOISE_MAX is None else f'at most {NOISE_MAX} by even stride'}): "
           + ", ".join(f"{s}: {n}" for (s, h), n in sorted(noisy[SIGMAS[0]][2].samples.items())), ""]
    for sg, (nt, nps, _) in noisy.items():
        md += [f"### sigma = {sg} m", ""] + table(nt, 12, ["cvm", "linear", "kinematic", "pfmap_plus (last)",
                                                               "pfmap_plus", MEM], ref="linear") + [""]
        md += ["pfmap_plus − linear, paired block bootstrap:", ""] + boot_table(nps, 12, "pfmap_plus", "linear", rng)
        md += ["", f"{MEM} − pfmap_plus, paired block bootstrap:", ""] + boot_table(nps, 12, MEM, "pfmap_plus", rng)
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
    md += ["", "## 4. Validation ablation of the memory (zara files of zara1's and zara2's validation splits, "
           "leave one file out), p = 12", "",
           "Window-weighted ADE/FDE over each scene's zara validation files (zara1: crowds_zara02, crowds_zara03; "
           "zara2: crowds_zara01, crowds_zara03), each with the memory of the site's other training files; noise on "
           "the scored file and the memory files. Rows switch one layer or term of the chosen weights off. The "
           "speed layer is built but no term reads it.", ""] + val_table(val)
    md += ["", "## 5. Grand Central, temporal split: memory of the first half of the frames, windows of the second "
           "half, p = 12", "",
           f"Memory: {gc_points} points of frames < {gc_cut}; {int(gcm.n.iloc[0])} windows of frames >= {gc_cut} "
           f"(at most {GC_MAX}). The self-check (the rule of a user's site, `harness.memory.self_check`) said: "
           f"{gc_note.removeprefix('note: ')}", "", "| method | ADE/FDE |", "|---|---|"]
    md += [f"| {r.method} | {fmt(r.ade, r.fde)} |" for r in gcm.itertuples()]
    c = cost.set_index("run")
    md += ["", "## 6. Cost per query (pfmap_plus, zara1's weights with every memory term on, crowds_zara02 "
           "validation windows, one process, best of 3 after a warm-up)", "",
           "| run | queries | seconds | ms per query |", "|---|---|---|---|"]
    md += [f"| {r.run} | {r.queries} | {r.seconds:.3f} | {r.ms_per_query:.4f} |" for r in cost.itertuples()]
    md.append(f"\nWith memory / without: {c.loc['with memory', 'seconds'] / c.loc['without memory', 'seconds']:.2f}x.")
    text = "\n".join(md).replace("{secs}", f"{g['secs']:.0f}") + "\n"
    (OUT / "site.md").write_text(text)
    print(text)


if __name__ == "__main__":
    if sys.argv[1:] == ["--render"]:
        with open(STATE, "rb") as fh:
            render(pickle.load(fh))
    else:
        main()
