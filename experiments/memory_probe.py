"""Probe of scene memory as a direction prior on the VALIDATION splits (leave one file out).

For each benchmark scene S and each validation file F of S's split whose site has other
recordings in S's training split (``data.sites.memory_files(S, "val")``: zara and students;
eth and hotel have none), the memory layers (``maps.memory.build_layers``) are built from
those training files, never from F's own recording. The speed model alone (``kinematic``, its
default velocity) is walked from the last observed position at its own speed profile, each
step's heading bent towards the memory's agreeing flow with weight ``w``
(``maps.memory.flow_rollout``; w = 0 is ``kinematic`` itself). p = 12.

Per scene and site, the chosen weight is the one with the smallest window-weighted ADE + FDE
over that site's validation files (0 where nothing beats it). This measures whether a
site's memory carries information; it is not wired into ``pfmap_plus``.

Writes ``results/memory_probe.csv`` and ``results/memory_probe.md``.
Run: ``nice python experiments/memory_probe.py``.
"""
from __future__ import annotations

import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from pfmap_jax import methods
from pfmap_jax.data.readers import SCENES, bundled_obstacles, file_stem, read_trajectories, split_files
from pfmap_jax.data.sites import memory_files, site_of
from pfmap_jax.data.windows import WindowConfig, windows_from_frame
from pfmap_jax.harness.evaluate import world_future
from pfmap_jax.maps.memory import build_layers, flow_rollout
from pfmap_jax.types import to_world

OUT = Path(__file__).resolve().parents[1] / "results"
WEIGHTS = (0.0, 0.1, 0.25, 0.5, 1.0)
FRAME_STEP = 10  # ETH/UCY frame numbers per 0.4 s step


def main():
    t0 = time.perf_counter()
    w = WindowConfig(pred_len=12)
    rows = []
    for scene in SCENES:
        mf = memory_files(scene, "val")
        for path in split_files(scene, "val"):
            stem = file_stem(path)
            if not mf[stem]:
                continue
            mem = build_layers([read_trajectories(p) for p in mf[stem]], FRAME_STEP)
            b = windows_from_frame(read_trajectories(path), w, name=stem, obstacles=bundled_obstacles(stem))
            truth = world_future(b)
            kin = np.asarray(methods.make("kinematic", methods.Context(window=w, scene=scene))(b))
            x0 = to_world(b.obs[:, -1:], b.origin, b.rotation)[:, 0]
            dist = np.linalg.norm(kin - x0[:, None], axis=-1)
            head = np.where(dist[:, -1:] > 1e-9, (kin[:, -1] - x0) / np.maximum(dist[:, -1:], 1e-9),
                            to_world(np.array([[[1.0, 0.0]]]), np.zeros((1, 2)), b.rotation)[:, 0])
            for wt in WEIGHTS:
                xs, _ = jax.vmap(lambda a, h, s, wt=wt: flow_rollout(mem, a, h, s, wt))(
                    jnp.asarray(x0, jnp.float32), jnp.asarray(head, jnp.float32), jnp.asarray(dist, jnp.float32))
                e = np.linalg.norm(np.asarray(xs) - truth, axis=-1)
                rows.append({"scene": scene, "file": stem, "site": site_of(stem), "memory": "+".join(
                    file_stem(p) for p in mf[stem]), "w": wt, "n": b.size, "ade": e.mean(), "fde": e[:, -1].mean()})
            print(scene, stem, f"{time.perf_counter() - t0:.0f}s", flush=True)
    df = pd.DataFrame(rows)
    OUT.mkdir(exist_ok=True)
    df.to_csv(OUT / "memory_probe.csv", index=False, float_format="%.5f")
    md = ["# Scene memory as a direction prior: validation probe (leave one file out)", "",
          f"Written by `experiments/memory_probe.py` ({time.perf_counter() - t0:.0f} s). kinematic's walk bent "
          "towards the memory's agreeing flow with weight w (w = 0: kinematic); p = 12; ADE/FDE in metres. "
          "Memory: the training files of the same site in the scene's split, less the file's own recording. "
          "Test splits and Grand Central are not read. Not wired into pfmap_plus.", "",
          "| scene | file | memory | n | " + " | ".join(f"w = {x:g}" for x in WEIGHTS) + " |",
          "|---|---|---|---|" + "---|" * len(WEIGHTS)]
    for (scene, stem), g in df.groupby(["scene", "file"], sort=False):
        r = g.set_index("w")
        md.append(f"| {scene} | {stem} | {g.memory.iloc[0]} | {int(g.n.iloc[0])} | "
                  + " | ".join(f"{r.loc[x, 'ade']:.3f}/{r.loc[x, 'fde']:.3f}" for x in WEIGHTS) + " |")
    md += ["", "## Weight per scene and site (window-weighted ADE + FDE over the site's validation files)", "",
           "| scene | site | chosen w | ADE/FDE at 0 | ADE/FDE at chosen |", "|---|---|---|---|---|"]
    for (scene, site), g in df.groupby(["scene", "site"], sort=False):
        agg = g.groupby("w").apply(lambda x: pd.Series({"ade": np.average(x.ade, weights=x.n),
                                                        "fde": np.average(x.fde, weights=x.n)}))
        best = (agg.ade + agg.fde).idxmin()
        md.append(f"| {scene} | {site} | {best:g} | {agg.loc[0.0, 'ade']:.3f}/{agg.loc[0.0, 'fde']:.3f} | "
                  f"{agg.loc[best, 'ade']:.3f}/{agg.loc[best, 'fde']:.3f} |")
    (OUT / "memory_probe.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
