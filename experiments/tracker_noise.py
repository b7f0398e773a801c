"""Choose the speed model's velocity estimator on the VALIDATION splits with synthetic tracker
noise (``pfmap_jax.harness.noise``: Gaussian, sigma = 0, 0.05, 0.1 m on every position of the
validation files, scored against the clean futures), leave-one-scene-out. p = 12.

Stage A (``kinematic``, the speed model alone, every validation window): the last
displacement, least-squares slopes of fixed windows and the adaptive window over a grid of
(lag weight ``velocity_bias``, jitter floor ``jitter_floor``), with and without the
jitter-debiased straightness. Per benchmark scene S (its validation split: the other
sequences' validation parts) the ``N_KEEP`` best eligible settings go on to stage B.

Stage B (``pfmap_plus`` with S's table values, every ``STRIDE``-th validation window): the
last displacement and the stage-A finalists. The rule, per scene S:

* eligible: objective (ADE + FDE) on clean data at most ``TOL`` above the last displacement's;
* chosen: the eligible setting with the smallest mean objective over sigma = 0.05 and 0.1.

Writes ``results/tracker_noise.csv`` (every evaluated point), ``results/tracker_noise.md``
and ``results/velocity_selection.csv`` (the chosen row per scene; ``methods/velocity_table``
holds them, ``tests/motion/test_velocity.py`` checks). ``POOLED`` (for a user's site, no scene): the
same rule on the mean of the five scenes' objectives. Run: ``nice python experiments/tracker_noise.py``.
"""
from __future__ import annotations

import itertools
import time
from pathlib import Path

import numpy as np
import pandas as pd

from pfmap_jax import methods
from pfmap_jax.data.readers import SCENES
from pfmap_jax.data.windows import WindowConfig
from pfmap_jax.harness.metrics import summarize
from pfmap_jax.harness.noise import noisy_scene_batch, subsample
from pfmap_jax.methods.velocity_table import VELOCITY_KEYS, VELOCITY_LOSO, VELOCITY_POOLED

OUT = Path(__file__).resolve().parents[1] / "results"
HORIZON, STRIDE, SIGMAS, TOL, N_KEEP = 12, 4, (0.0, 0.05, 0.1), 0.002, 2
LAST = {"velocity": "last", "velocity_steps": 3, "velocity_bias": 1.0, "jitter_floor": 0.0, "jitter_debias": False}


def candidates() -> list[dict]:
    out = [dict(LAST)]
    out += [{**LAST, "velocity": "ls", "velocity_steps": m} for m in (2, 3, 5)]
    for b, f, d in itertools.product((0.5, 1.0, 2.0), (0.0, 0.01, 0.02, 0.03), (False, True)):
        out.append({**LAST, "velocity": "adaptive", "velocity_bias": b, "jitter_floor": f, "jitter_debias": d})
    return out


def label(v: dict) -> str:
    if v["velocity"] == "last":
        return "last"
    if v["velocity"] == "ls":
        return f"ls m={v['velocity_steps']}"
    return (f"adaptive bias={v['velocity_bias']:g} floor={v['jitter_floor']:g}"
            + (" debias" if v["jitter_debias"] else ""))


class Scorer:
    def __init__(self):
        self.window = WindowConfig(pred_len=HORIZON)
        self.rows = []

    def data(self, scene, sigma, stride):
        b, t = noisy_scene_batch(scene, "val", self.window, sigma)
        return subsample(b, t, stride) if stride > 1 else (b, t)

    def score(self, stage, method, scene, sigma, v: dict | None, stride=1):
        b, t = self.data(scene, sigma, stride)
        opts = () if v is None else tuple((k, str(int(x)) if isinstance(x, bool) else repr(x) if isinstance(
            x, float) else str(x)) for k, x in v.items())
        m = summarize(methods.make(method, methods.Context(window=self.window, scene=scene, options=opts))(b), t)
        row = {"stage": stage, "method": method, "scene": scene, "sigma": sigma, "setting": label(v) if v else "",
               **(v or {}), "n": m["n"], "ade": m["ade"], "fde": m["fde"]}
        self.rows.append(row)
        return m["ade"] + m["fde"]


def pick(obj: dict, settings: list[str]) -> str:
    """obj[(setting, sigma)] -> the rule's choice among ``settings``."""
    ok = [s for s in settings if obj[(s, 0.0)] <= obj[("last", 0.0)] + TOL]
    return min(ok, key=lambda s: np.mean([obj[(s, sg)] for sg in SIGMAS if sg > 0]))


def main():
    t0 = time.perf_counter()
    sc = Scorer()
    cands = {label(v): v for v in candidates()}
    # stage A: kinematic, every validation window
    objA = {s: {} for s in SCENES}
    for name, v in cands.items():
        for sg in SIGMAS:
            for s in SCENES:
                objA[s][(name, sg)] = sc.score("A", "kinematic", s, sg, v)
        print(f"A {name} {time.perf_counter() - t0:.0f}s", flush=True)
    for s in SCENES:  # references
        for sg in SIGMAS:
            for m in ("cvm", "linear"):
                sc.score("A", m, s, sg, None)
    final = {s: [] for s in SCENES}
    for s in SCENES:
        rest = [n for n in cands if n != "last"]
        for _ in range(N_KEEP):
            c = pick(objA[s], rest)
            if c == "last":
                break
            final[s].append(c)
            rest.remove(c)
    finalists = ["last"] + sorted({c for s in SCENES for c in final[s]})
    print("finalists", finalists, flush=True)
    # stage B: pfmap_plus with each scene's table values, every STRIDE-th window
    objB = {s: {} for s in SCENES}
    for name in finalists:
        for sg in SIGMAS:
            for s in SCENES:
                objB[s][(name, sg)] = sc.score("B", "pfmap_plus", s, sg, cands[name], STRIDE)
        print(f"B {name} {time.perf_counter() - t0:.0f}s", flush=True)
    for s in SCENES:
        for sg in SIGMAS:
            for m in ("cvm", "linear"):
                sc.score("B", m, s, sg, None, STRIDE)
    chosen = {s: pick(objB[s], finalists) for s in SCENES}
    pooled_obj = {k: float(np.mean([objB[s][k] for s in SCENES])) for k in objB[SCENES[0]]}
    chosen["POOLED"] = pick(pooled_obj, finalists)

    df = pd.DataFrame(sc.rows)
    OUT.mkdir(exist_ok=True)
    df.to_csv(OUT / "tracker_noise.csv", index=False, float_format="%.5f")
    sel = pd.DataFrame([{"scene": s, "setting": c, **cands[c]} for s, c in chosen.items()])
    sel.to_csv(OUT / "velocity_selection.csv", index=False)
    code = {**VELOCITY_LOSO, "POOLED": VELOCITY_POOLED}
    agree = all({k: code[s][k] for k in VELOCITY_KEYS} == {k: cands[c][k] for k in VELOCITY_KEYS}
                for s, c in chosen.items())

    def table(stage, method_rows):
        d = df[df.stage == stage]
        lines = ["| setting | sigma | " + " | ".join(SCENES) + " | mean |", "|---|---|" + "---|" * (len(SCENES) + 1)]
        for method, setting in method_rows:
            for sg in SIGMAS:
                r = d[(d.method == method) & (d.setting == setting) & (d.sigma == sg)].set_index("scene")
                cells = [f"{r.loc[s, 'ade']:.3f}/{r.loc[s, 'fde']:.3f}" for s in SCENES]
                lines.append(f"| {method} {setting} | {sg:g} | " + " | ".join(cells)
                             + f" | {r.ade.mean():.4f}/{r.fde.mean():.4f} |")
        return lines

    nA = {s: sc.data(s, 0.0, 1)[0].size for s in SCENES}
    nB = {s: sc.data(s, 0.0, STRIDE)[0].size for s in SCENES}
    md = ["# Velocity estimator under tracker noise (validation splits only)", "",
          f"Written by `experiments/tracker_noise.py` ({time.perf_counter() - t0:.0f} s). Gaussian noise of sigma m "
          "on x and y of every position of each validation file (one draw per row, seeded per file), scored "
          f"against the clean futures; p = {HORIZON}; ADE/FDE in metres; each benchmark scene's validation split "
          "(the other sequences' validation parts). Test splits and Grand Central are not read.", "",
          f"Rule per scene: eligible if the clean objective (ADE + FDE) is at most {TOL} m above the last "
          "displacement's; chosen: the eligible setting with the smallest mean objective at sigma = 0.05 and 0.1.",
          "", f"## Stage A: kinematic (speed model alone), every window (n = {nA})", ""]
    top = sorted({c for s in SCENES for c in final[s]})
    md += table("A", [("cvm", ""), ("linear", ""), ("kinematic", "last")] + [("kinematic", c) for c in top])
    md += ["", "Every stage-A setting: `results/tracker_noise.csv`. Finalists per scene: "
           + "; ".join(f"{s}: {', '.join(final[s]) or 'none'}" for s in SCENES), "",
           f"## Stage B: pfmap_plus (its table values per scene), every {STRIDE}th window (n = {nB})", ""]
    md += table("B", [("cvm", ""), ("linear", "")] + [("pfmap_plus", c) for c in finalists])
    md += ["", "## Chosen", "", "| scene | setting |", "|---|---|"]
    md += [f"| {s} | {c} |" for s, c in chosen.items()]
    md += ["", f"The table in `pfmap_jax/methods/velocity_table.py` {'MATCHES' if agree else 'DOES NOT match'} "
           "these rows (`tests/motion/test_velocity.py` holds it to `results/velocity_selection.csv`)."]
    (OUT / "tracker_noise.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
