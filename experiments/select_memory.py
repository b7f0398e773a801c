"""Choose the scene memory's weights of ``pfmap_plus`` on the VALIDATION splits, leave one file
out, clean and with synthetic tracker noise.

For a benchmark scene S, its test windows read the memory of S's test site (``data.sites``:
zara1, zara2 -> zara; univ -> students; eth, hotel: none). Its weights are chosen on S's
validation files of that site, each scored with the memory of the **other** training files of
the site (``memory_files(S, "val")``: zara1's crowds_zara02 val windows learn from
crowds_zara03's training part). univ's only students validation file is uni_examples, whose
memory would be empty (students001/003 are univ's test files): no validation, weights 0; eth
and hotel have no memory. ``POOLED`` (a user's own site, ``pfmap predict --memory``) is chosen
on every evaluated validation file together: zara1's and zara2's rows and eth's split (every
zara and students validation file, each with its leave-one-out memory).

Noise: sigma = 0, 0.05, 0.1 m of Gaussian noise on every position of the scored file AND of the
memory files (a tracker's history is as noisy as its output; ``harness.noise``), scored against
the clean futures. The criterion is the window-weighted ADE + FDE at p = 12, averaged over the
three noise levels; a row other than all-zero must beat all-zero by ``MARGIN`` or the weights
stay 0 (the memory does not help there).

Grid: ``memory_goal_w`` x ``memory_w`` x ``memory_density_w`` (``GRID``). Test splits and
Grand Central are never read.

Writes ``results/memory_selection.csv`` (every evaluated row), ``results/memory_selection.md``
and the ``MEMORY_LOSO`` / ``MEMORY_POOLED`` block of ``pfmap_jax/methods/plus.py``.
Run: ``nice python experiments/select_memory.py``.
"""
from __future__ import annotations

import itertools
import re
import time
from pathlib import Path

import numpy as np
import pandas as pd

from pfmap_jax import methods
from pfmap_jax.data.readers import bundled_obstacles, file_stem, read_trajectories, split_files
from pfmap_jax.data.sites import memory_files, site_of
from pfmap_jax.data.windows import WindowConfig, windows_from_frame
from pfmap_jax.errors import DataError
from pfmap_jax.harness.noise import file_seed, noisy_frame
from pfmap_jax.maps.memory import build_layers
from pfmap_jax.methods.plus import MEMORY_KEYS
from pfmap_jax.types import to_local, to_world

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results"
GRID = {"memory_goal_w": (0.0, 0.1, 0.2, 0.3, 0.5), "memory_w": (0.0, 10.0), "memory_density_w": (0.0, 10.0)}
SIGMAS = (0.0, 0.05, 0.1)
MARGIN = 0.002  # metres of ADE + FDE a non-zero row must gain over all-zero
FRAME_STEP = 10  # ETH/UCY frame numbers per 0.4 s step
CHOSEN_ON = {"zara1": ("zara1",), "zara2": ("zara2",), "POOLED": ("zara1", "zara2", "eth")}
EVALUATED = ("zara1", "zara2", "eth")


def val_file(path, sigma: float, window: WindowConfig):
    """(noisy windows of one validation file, clean world futures)."""
    stem = file_stem(path)
    df = read_trajectories(path)
    obst = bundled_obstacles(stem)
    clean = windows_from_frame(df, window, name=stem, obstacles=obst)
    noisy = windows_from_frame(noisy_frame(df, sigma, file_seed(stem, sigma)), window, name=stem, obstacles=obst)
    if not (np.array_equal(clean.agent_id, noisy.agent_id) and np.array_equal(clean.start_frame, noisy.start_frame)):
        raise DataError(f"{stem}: noisy windows differ from the clean ones")
    truth = to_world(clean.fut, clean.origin, clean.rotation)
    return noisy._replace(fut=to_local(truth, noisy.origin, noisy.rotation)), truth


def memory_of(files, sigma: float):
    """The layers of memory files at noise sigma (each file its own seed)."""
    return build_layers([noisy_frame(read_trajectories(p), sigma, file_seed("memory:" + file_stem(p), sigma))
                         for p in files], FRAME_STEP)


def evaluate_rows(window: WindowConfig) -> pd.DataFrame:
    rows, t0 = [], time.perf_counter()
    combos = [dict(zip(GRID, c)) for c in itertools.product(*GRID.values())]
    for scene in EVALUATED:
        mf = memory_files(scene, "val")
        for path in split_files(scene, "val"):
            stem = file_stem(path)
            if not mf[stem]:
                continue
            for sigma in SIGMAS:
                batch, truth = val_file(path, sigma, window)
                mem = memory_of(mf[stem], sigma)
                for c in combos:
                    ctx = methods.Context(window=window, scene=scene, memory=mem, options=tuple(c.items()))
                    e = np.linalg.norm(np.asarray(methods.make("pfmap_plus", ctx)(batch)) - truth, axis=-1)
                    rows.append({"scene": scene, "file": stem, "site": site_of(stem), "sigma": sigma,
                                 "memory": "+".join(file_stem(p) for p in mf[stem]), **c, "n": batch.size,
                                 "ade": e.mean(), "fde": e[:, -1].mean()})
                print(scene, stem, sigma, f"{time.perf_counter() - t0:.0f}s", flush=True)
    return pd.DataFrame(rows)


def choose(df: pd.DataFrame, scenes, site: str | None):
    """(chosen weights {key: value}, criterion table by weights) on the rows of ``scenes``
    (and of ``site`` when given): window-weighted ADE + FDE, mean over the noise levels."""
    d = df[df.scene.isin(scenes)]
    if site is not None:
        d = d[d.site == site]
    keys = list(GRID)
    per_sigma = d.groupby(keys + ["sigma"]).apply(
        lambda x: pd.Series({"ade": np.average(x.ade, weights=x.n), "fde": np.average(x.fde, weights=x.n)}))
    crit = per_sigma.groupby(keys).mean()
    crit["score"] = crit.ade + crit.fde
    zero = tuple(0.0 for _ in keys)
    best = crit.score.idxmin()
    if crit.score[zero] - crit.score[best] < MARGIN:
        best = zero
    return dict(zip(keys, best)), crit


def table_block(loso: dict, pooled: dict) -> str:
    fmt = lambda r: "{" + ", ".join(f'"{k}": {float(r[k])}' for k in MEMORY_KEYS) + "}"  # noqa: E731
    lines = ["MEMORY_LOSO = {"] + [f'    "{s}": {fmt(r)},' for s, r in loso.items()] + ["}"]
    return "\n".join(lines + [f"MEMORY_POOLED = {fmt(pooled)}"])


def main():
    t0 = time.perf_counter()
    window = WindowConfig(pred_len=12)
    df = evaluate_rows(window)
    zero = {k: 0.0 for k in MEMORY_KEYS}
    loso = {s: dict(zero) for s in ("eth", "hotel", "univ", "zara1", "zara2")}
    crits = {}
    for name, scenes in CHOSEN_ON.items():
        chosen, crits[name] = choose(df, scenes, "zara" if name in ("zara1", "zara2") else None)
        if name in loso:
            loso[name] = chosen
        else:
            pooled = chosen
    OUT.mkdir(exist_ok=True)
    df.to_csv(OUT / "memory_selection.csv", index=False, float_format="%.5f")
    src = ROOT / "pfmap_jax" / "methods" / "plus.py"
    text = src.read_text()
    pat = re.compile(r"(# ---- written by experiments/select_memory.py[^\n]*\n)(.*?)(\n# ---- end of the selected memory)",
                     re.S)
    text, n = pat.subn(lambda m: m.group(1) + table_block(loso, pooled) + m.group(3), text)
    if n != 1:
        raise SystemExit("methods/plus.py: the MEMORY_LOSO block markers are missing")
    src.write_text(text)
    keys = list(GRID)
    md = ["# Scene memory weights of pfmap_plus, chosen on validation (leave one file out)", "",
          f"Written by `experiments/select_memory.py` ({time.perf_counter() - t0:.0f} s, one process). p = 12; "
          "criterion: window-weighted ADE + FDE, the mean over tracker noise sigma = 0, 0.05, 0.1 m (noise on the "
          "scored file and on the memory files, scored against the clean futures); a non-zero row must gain "
          f"{MARGIN} m over all-zero. Memory: the site's other training files (never the file's own recording). "
          "Test splits and Grand Central are not read.", "",
          "## Chosen rows (the `MEMORY_LOSO` / `MEMORY_POOLED` table of `pfmap_jax/methods/plus.py`)", "",
          "| scene | chosen on | " + " | ".join(keys) + " | ADE/FDE all-zero | ADE/FDE chosen |",
          "|---|---|" + "---|" * len(keys) + "---|---|"]
    for name in ("eth", "hotel", "univ", "zara1", "zara2", "POOLED"):
        row = pooled if name == "POOLED" else loso[name]
        if name not in crits:
            why = "no memory (site has no other recording)" if name in ("eth", "hotel") else \
                "no validation (uni_examples' memory would be empty)"
            md.append(f"| {name} | {why} | " + " | ".join(f"{row[k]:g}" for k in keys) + " | – | – |")
            continue
        c = crits[name]
        z, b = c.loc[(0.0,) * len(keys)], c.loc[tuple(row[k] for k in keys)]
        on = "zara val files of " + name if name != "POOLED" else "every evaluated val file (zara1, zara2, eth splits)"
        md.append(f"| {name} | {on} | " + " | ".join(f"{row[k]:g}" for k in keys)
                  + f" | {z.ade:.4f}/{z.fde:.4f} | {b.ade:.4f}/{b.fde:.4f} |")
    md += ["", "## Per site (eth's split: every zara and students validation file), noise-averaged", "",
           "| site | best " + " / ".join(keys) + " | ADE/FDE all-zero | ADE/FDE best |", "|---|---|---|---|"]
    for site in ("zara", "students"):
        chosen, c = choose(df, ("eth",), site)
        z, b = c.loc[(0.0,) * len(keys)], c.loc[tuple(chosen[k] for k in keys)]
        md.append(f"| {site} | {' / '.join(f'{chosen[k]:g}' for k in keys)} | {z.ade:.4f}/{z.fde:.4f} | "
                  f"{b.ade:.4f}/{b.fde:.4f} |")
    md += ["", "## Every row (noise-averaged criterion), zara1 / zara2 zara files", "",
           "| " + " | ".join(keys) + " | zara1 ADE/FDE | zara2 ADE/FDE |", "|" + "---|" * (len(keys) + 2)]
    for idx in crits["zara1"].index:
        a, b = crits["zara1"].loc[idx], crits["zara2"].loc[idx]
        md.append("| " + " | ".join(f"{v:g}" for v in idx) + f" | {a.ade:.4f}/{a.fde:.4f} | {b.ade:.4f}/{b.fde:.4f} |")
    (OUT / "memory_selection.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
