"""Choose the continuous parameters of ``pfmap_plus`` and ``kinematic`` on the VALIDATION
splits (never a test split), leave-one-scene-out.

For benchmark scene S the values are chosen on S's validation split: the validation parts
of the OTHER sequences (``scene_batch(S, "val")``), so nothing chosen for S has seen a file
of S's test sequences. Every second validation window (a fixed stride) at p = 12;
objective ADE + FDE. The search is coordinate-wise around the research values
(``research/motion_report.md`` on branch ``motion``):

1. speed model ``(decel, kappa)`` on ``SPEED_GRID`` with the group term at its research
   value (``social_w, social_sx, social_sv`` = 1, 1.5, 0.3),
2. the group term ``(social_w, social_sx, social_sv)`` on ``GROUP_GRID`` at stage 1's choice.

``w_goal`` stays 16 (only w_goal / sigma^2 matters; it was shared by all scenes in the
research) and the map weights are the paper's. The ``POOLED`` row is chosen the same way
on the mean of the five scenes' objectives, so it has seen every benchmark sequence's
validation part: it is for ``pfmap predict`` on a user's own site (and the Grand Central
check) only, never for scoring the benchmark. ``kinematic`` gets its own ``(decel, kappa)``
on ``KIN_GRID``.

Writes ``results/motion_selection.csv`` (the chosen rows; ``methods/plus.py`` holds them,
``tests/methods/test_methods_plus.py`` checks) and ``.md``, and every evaluated point in
``results/motion_selection_grid.csv``. Run: ``nice python experiments/select_motion.py``.
"""
from __future__ import annotations

import itertools
import time
from pathlib import Path

import numpy as np
import pandas as pd

from pfmap_jax import methods
from pfmap_jax.data.readers import SCENES
from pfmap_jax.data.windows import WindowConfig, scene_batch
from pfmap_jax.harness.agent_scores import world_future
from pfmap_jax.harness.metrics import summarize
from pfmap_jax.methods.plus import KINEMATIC_LOSO, KINEMATIC_POOLED, PLUS_LOSO, PLUS_POOLED

OUT = Path(__file__).resolve().parents[1] / "results"
STRIDE, HORIZON = 2, 12
SPEED_GRID = {"decel": [0.005, 0.01, 0.015], "kappa": [0.5, 1.0, 1.5, 2.0]}
GROUP_GRID = {"social_w": [0.5, 1.0], "social_sx": [1.0, 1.5, 2.0], "social_sv": [0.3, 0.5]}
GROUP_START = {"social_w": 1.0, "social_sx": 1.5, "social_sv": 0.3}
KIN_GRID = {"decel": [0.005, 0.01, 0.015], "kappa": [0.5, 1.0, 1.5, 2.0, 3.0]}
W_GOAL = 16.0
KEYS = ("decel", "kappa", "social_w", "social_sx", "social_sv")


def grid(spec: dict) -> list[dict]:
    return [dict(zip(spec, v)) for v in itertools.product(*spec.values())]


class Scorer:
    """ADE/FDE of a method with given values on each scene's validation subsample (cached)."""

    def __init__(self):
        self.window = WindowConfig(pred_len=HORIZON)
        self.batches = {}
        for s in SCENES:
            b = scene_batch(s, "val", self.window)
            self.batches[s] = b.take(np.arange(0, b.size, STRIDE))
        self.truth = {s: world_future(b) for s, b in self.batches.items()}
        self.cache, self.log = {}, []

    def score(self, method: str, scene: str, values: dict) -> tuple[float, float]:
        key = (method, scene, tuple(sorted(values.items())))
        if key not in self.cache:
            opts = tuple((k, repr(float(v))) for k, v in values.items())
            if method == "pfmap_plus":
                opts += (("w_goal", repr(W_GOAL)),)
            pred = methods.make(method, methods.Context(window=self.window, scene=scene, options=opts))(
                self.batches[scene])
            m = summarize(pred, self.truth[scene])
            self.cache[key] = (m["ade"], m["fde"])
            self.log.append({"method": method, "scene": scene, **values, "ade": m["ade"], "fde": m["fde"]})
        return self.cache[key]

    def objective(self, method: str, scene: str | None, values: dict) -> float:
        scenes = SCENES if scene is None else (scene,)
        return float(np.mean([sum(self.score(method, s, values)) for s in scenes]))


def choose(sc: Scorer, method: str, scene: str | None) -> dict:
    """Coordinate-wise choice for one scene (None: pooled over the five)."""
    if method == "kinematic":
        return min(grid(KIN_GRID), key=lambda v: sc.objective(method, scene, v))
    speed = min(grid(SPEED_GRID), key=lambda v: sc.objective(method, scene, {**v, **GROUP_START}))
    group = min(grid(GROUP_GRID), key=lambda v: sc.objective(method, scene, {**speed, **v}))
    return {**speed, **group}


def main():
    t0 = time.perf_counter()
    sc = Scorer()
    rows = []
    for method in ("kinematic", "pfmap_plus"):
        for scene in (*SCENES, None):
            v = choose(sc, method, scene)
            scenes = SCENES if scene is None else (scene,)
            ade = float(np.mean([sc.score(method, s, v)[0] for s in scenes]))
            fde = float(np.mean([sc.score(method, s, v)[1] for s in scenes]))
            row = {"method": method, "scene": scene or "POOLED", **{k: v.get(k, "") for k in KEYS},
                   "w_goal": W_GOAL if method == "pfmap_plus" else "", "val_ade": ade, "val_fde": fde}
            rows.append(row)
            print(row, f"{time.perf_counter() - t0:.0f}s", flush=True)
    cvm = {}
    for s in SCENES:
        m = summarize(methods.make("cvm", methods.Context(window=sc.window, scene=s))(sc.batches[s]), sc.truth[s])
        cvm[s] = (m["ade"], m["fde"])
    df = pd.DataFrame(rows)
    OUT.mkdir(exist_ok=True)
    df.to_csv(OUT / "motion_selection.csv", index=False)
    pd.DataFrame(sc.log).to_csv(OUT / "motion_selection_grid.csv", index=False, float_format="%.5f")

    code = {("pfmap_plus", s): r for s, r in PLUS_LOSO.items()} | {("pfmap_plus", "POOLED"): PLUS_POOLED}
    code |= {("kinematic", s): r for s, r in KINEMATIC_LOSO.items()} | {("kinematic", "POOLED"): KINEMATIC_POOLED}
    agree = all(all(float(r[k]) == float(code[(r["method"], r["scene"])][k]) for k in code[(r["method"], r["scene"])])
                for r in rows)
    md = ["# Selecting pfmap_plus's and kinematic's continuous parameters (validation splits only)", "",
          f"Written by `experiments/select_motion.py` ({time.perf_counter() - t0:.0f} s). Each benchmark scene S: "
          f"chosen on S's validation split (the other sequences' validation parts; S's test files never read), "
          f"every {STRIDE}nd window, p = {HORIZON}, objective ADE + FDE; coordinate-wise: (decel, kappa) on "
          f"{SPEED_GRID}, then the group term on {GROUP_GRID}; w_goal = {W_GOAL}. kinematic: (decel, kappa) on "
          f"{KIN_GRID}. POOLED: the mean objective of the five splits; it has seen every sequence's validation "
          "part, so it is only for a user's own site and the Grand Central check.", "",
          "| method | scene | decel | kappa | social_w | social_sx | social_sv | val ADE/FDE | cvm ADE/FDE |",
          "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        c = cvm.get(r["scene"])
        if c is None:
            c = (np.mean([cvm[s][0] for s in SCENES]), np.mean([cvm[s][1] for s in SCENES]))
        md.append(f"| {r['method']} | {r['scene']} | " + " | ".join(str(r[k]) for k in KEYS)
                  + f" | {r['val_ade']:.3f}/{r['val_fde']:.3f} | {c[0]:.3f}/{c[1]:.3f} |")
    md += ["", f"The tables in `pfmap_jax/methods/plus.py` {'MATCH' if agree else 'DO NOT match (copy these rows there)'} "
           "these rows; `tests/methods/test_methods_plus.py` holds them to this file."]
    (OUT / "motion_selection.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
