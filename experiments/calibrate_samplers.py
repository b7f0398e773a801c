"""Calibrate the samplers' noise and temperature on VALIDATION KDE NLL (issue 12).

For each leave-one-out test scene S the parameters are chosen on S's validation split
(``scene_batch(S, "val")``: the validation parts of the other sequences, so the choice
never sees S), and once more on the union of every validation file ("all"), the setting
``pfmap predict`` uses. The criterion is the Trajectron++ KDE NLL of 20 samples per agent
at p = 12 (``harness.distribution.kde_nll``), mean over agents; never min-ADE. The test
splits are not read.

Samplers:
  cvm     noisy constant velocity (methods/noisy_cv.py): variant constant | walk, a grid
          over sigma_heading x sigma_speed; every validation sample.
  pfmap   the map sampler (model.PFMap.draw_local): a coordinate search over the destination
          noise and the Boltzmann temperature, on every MAP_STRIDE-th validation sample (each
          grid point redraws the map and the walks: about a deterministic run per point).
  pfmap_plus  the mixture of methods/mixture.py: a fraction ``mix`` of the 20 samples are the
          top matched futures (residual form), the rest noisy steps around its own prediction
          (methods/noisy_steps.py). The prediction once per scene on every MAP_STRIDE-th
          validation sample; mix 0 (noisy steps alone) on cvm's full grid (variant x
          sigma_heading x sigma_speed), every mix of MIXES on the walk variant over
          MIX_SIGMAS x MIX_SIGMAS. The validation candidates leave each window's own sequence
          out of the database (``tune.batches.loo_candidates``, exclude="file"): at test time the
          test scene is not in its database either, and a same-sequence match would make the
          candidates look better on validation than they can be on a test scene.

Writes results/calibration.csv (every grid point: method, scene, parameters, n, nll) and
results/calibration.md (the choices, the best of each alternative, the per-scene grids).
The chosen values are copied into the code tables (noisy_cv.CVM_NOISE, pfmap.MAP_SAMPLER,
noisy_steps.STEP_NOISE, mixture.MIX); tests/methods/test_samplers.py checks the code against calibration.csv.
Run: python experiments/calibrate_samplers.py [--methods cvm,pfmap,pfmap_plus] [--resume]
"""
from __future__ import annotations

import argparse
import itertools
import os
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pandas as pd

from pfmap_jax.data.readers import SCENES, data_root
from pfmap_jax.data.windows import WindowConfig, concat, load_file, scene_batch
from pfmap_jax.harness.distribution import kde_nll
from pfmap_jax.methods.base import Context, row_keys
from pfmap_jax.methods.noisy_cv import CVM_NOISE, VARIANTS, noisy_constant_velocity
from pfmap_jax.methods.mixture import MIX, mix_count, mix_samples
from pfmap_jax.methods.noisy_steps import STEP_NOISE, noisy_steps
from pfmap_jax.data.database import build_database
from pfmap_jax.tune.batches import loo_candidates
from pfmap_jax.methods import make as make_method
from pfmap_jax.methods.pfmap import MAP_SAMPLER, model_from_context
from pfmap_jax.types import to_local
from pfmap_jax.models.pfmap import SamplerConfig

OUT = Path(__file__).resolve().parents[1] / "results"
HORIZON = 12
SAMPLES = 20
SEED = 1  # calibration draws; evaluation uses its own --seed (default 0)
SIGMAS = [0.01, 0.02, 0.04, 0.07, 0.1, 0.15, 0.2, 0.3, 0.45, 0.7]
COLUMNS = ["method", "scene", "variant", "tau", "sigma_heading", "sigma_speed", "mix", "n", "nll", "fallback"]
MAP_STRIDE = 8
MAP_TAU0 = 0.03
MAP_SIGMAS = ([0.1, 0.15, 0.22, 0.33, 0.5, 0.75], [0.2, 0.3, 0.45, 0.7, 1.0, 1.5])  # sigma_heading, sigma_speed
MAP_TAUS = [0.01, 0.03, 0.1, 0.3]
MAP_METHODS = ["pfmap"]  # the map sampler (coordinate search)
STEP_METHODS = ["pfmap_plus"]  # noisy steps around the prediction (full grid, like cvm)
GRID_METHODS = ["cvm"] + STEP_METHODS
MIXES = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]  # fractions of the 20 samples: 2, 4, .. 20 matches
MIX_SIGMAS = [0.07, 0.1, 0.15, 0.2, 0.3, 0.45, 0.7]  # the step noise beside a mixture (walk)
SAME = "cvm_same_windows"  # reference rows: cvm's chosen sampler on the step methods' subsample (chooses nothing)


def val_batches(window):
    """{scene: its validation split} and "all": every validation file once."""
    out = {s: scene_batch(s, "val", window) for s in SCENES}
    out["all"] = concat([load_file(p, window) for p in sorted((data_root() / "val").glob("*.txt"))])
    return out


def nll(samples, batch) -> float:
    return float(np.mean(np.asarray(kde_nll(samples, jnp.asarray(batch.fut, jnp.float32)))))


def calibrate_cvm(batches) -> list[dict]:
    rows = []
    for scene, b in batches.items():
        obs = jnp.asarray(b.obs, jnp.float32)
        keys = row_keys(b, SEED)
        for variant, sh, ss in itertools.product(VARIANTS, SIGMAS, SIGMAS):
            smp = noisy_constant_velocity(obs, keys, jnp.float32(sh), jnp.float32(ss), k=SAMPLES, p=HORIZON,
                                          walk=variant == "walk")
            rows.append(dict(method="cvm", scene=scene, variant=variant, tau=np.nan, sigma_heading=sh,
                             sigma_speed=ss, n=b.size, nll=nll(smp, b), fallback=0.0))
        best = min((r for r in rows if r["scene"] == scene), key=lambda r: r["nll"])
        print(f"cvm {scene}: best {best['variant']} {best['sigma_heading']} {best['sigma_speed']} "
              f"nll {best['nll']:.3f}", flush=True)
    return rows


def val_candidates(b, scene, window):
    """Top-SAMPLES matched futures of validation windows in residual form (as
    ``matching.candidates(..., residual=True)``), each window's own sequence left out of the
    scene's training database -> (cand [B, SAMPLES, p, 2], mask [B, SAMPLES])."""
    db = build_database(None if scene == "all" else scene, window)
    cand, mask, idx = loo_candidates(b, db, SAMPLES, exclude="file", mode="fast")
    safe = np.maximum(idx, 0)
    v_c = db.obs[safe, -1] - db.obs[safe, -2]  # [B, k, 2]
    v_q = np.asarray(b.obs[:, -1] - b.obs[:, -2])  # [B, 2]
    t = np.arange(1, cand.shape[2] + 1)[:, None]
    cand = np.where(mask[..., None, None], cand + t * (v_q[:, None, None, :] - v_c[:, :, None, :]), 0.0)
    return jnp.asarray(cand, jnp.float32), jnp.asarray(mask)


def calibrate_steps(method, batches, window) -> list[dict]:
    """The mixture around ``method``'s own prediction (every MAP_STRIDE-th validation sample):
    mix 0 on cvm's grid, every MIXES weight on the walk variant over MIX_SIGMAS."""
    rows = []
    for scene, full in batches.items():
        b = full.take(np.arange(0, full.size, MAP_STRIDE))
        ctx = Context(window=window, scene=None if scene == "all" else scene)
        t0 = time.perf_counter()
        world = make_method(method, ctx)(b)  # any deterministic method: its own prediction is the mean
        mean = jnp.asarray(to_local(world, b.origin, b.rotation), jnp.float32)
        start, keys = jnp.asarray(b.obs[:, -1], jnp.float32), row_keys(b, SEED)
        cand, mask = val_candidates(b, scene, window)
        variant, sh, ss = CVM_NOISE[None if scene == "all" else scene]
        ref = noisy_constant_velocity(jnp.asarray(b.obs, jnp.float32), keys, jnp.float32(sh), jnp.float32(ss),
                                      k=SAMPLES, p=HORIZON, walk=variant == "walk")
        rows.append(dict(method=SAME, scene=scene, variant=variant, tau=np.nan, sigma_heading=sh, sigma_speed=ss,
                         mix=np.nan, n=b.size, nll=nll(ref, b), fallback=0.0))
        grid = [(0.0, v, sh, ss) for v, sh, ss in itertools.product(VARIANTS, SIGMAS, SIGMAS)]
        grid += [(mx, "walk", sh, ss) for mx, sh, ss in itertools.product(MIXES, MIX_SIGMAS, MIX_SIGMAS)]
        for mx, variant, sh, ss in grid:
            smp = noisy_steps(mean, start, keys, jnp.float32(sh), jnp.float32(ss), k=SAMPLES, walk=variant == "walk")
            m = mix_count(mx, SAMPLES)
            smp = mix_samples(smp, cand, mask, m=m)
            rows.append(dict(method=method, scene=scene, variant=variant, tau=np.nan, sigma_heading=sh,
                             sigma_speed=ss, mix=mx, n=b.size, nll=nll(smp, b),
                             fallback=float(1.0 - np.asarray(mask[:, :m]).mean()) if m else 0.0))
        best = min((r for r in rows if r["scene"] == scene), key=lambda r: r["nll"])
        print(f"{method} {scene}: best mix {best['mix']} {best['variant']} {best['sigma_heading']} "
              f"{best['sigma_speed']} nll {best['nll']:.3f} ({time.perf_counter() - t0:.0f} s)", flush=True)
    return rows


def _map_point(model, b, keys, variant, tau, sh, ss) -> tuple[float, float]:
    cfg = SamplerConfig(jnp.float32(tau), jnp.float32(sh), jnp.float32(ss), jnp.asarray(variant == "walk"))
    smp, reached = model.draw_local(b, SAMPLES, keys, cfg)
    return nll(jnp.asarray(smp, jnp.float32), b), float(1.0 - reached.mean())


def calibrate_map(method, batches, window, prev=None) -> list[dict]:
    """Coordinate search (the map's sampling costs about a deterministic run per point):
    a hill climb on the MAP_SIGMAS grid at MAP_TAU0 (walk noise) from its second point
    (each step to the best of the 8 grid neighbours, until the centre is best, so that the
    choice is never on an edge the grid could extend), then MAP_TAUS at the best sigmas,
    then the constant-noise variant at the best point. Every MAP_STRIDE-th validation
    sample. ``prev``: rows of an earlier run (same method, scene and n) reused, not redrawn."""
    rows = []
    for scene, full in batches.items():
        b = full.take(np.arange(0, full.size, MAP_STRIDE))
        ctx = Context(window=window, scene=None if scene == "all" else scene)
        done, model = {}, None
        if prev is not None:
            old = prev[(prev.method == method) & (prev.scene == scene) & (prev.n == b.size)]
            for r in old.itertuples():
                done[r.variant, float(r.tau), float(r.sigma_heading), float(r.sigma_speed)] = (r.nll, r.fallback)
                rows.append(dict(method=method, scene=scene, variant=r.variant, tau=r.tau,
                                 sigma_heading=r.sigma_heading, sigma_speed=r.sigma_speed, n=r.n, nll=r.nll,
                                 fallback=r.fallback))
        keys = row_keys(b, SEED)

        def run(variant, tau, sh, ss):
            nonlocal model
            key = (variant, float(tau), float(sh), float(ss))
            if key not in done:
                model = model or model_from_context(ctx)
                t0 = time.perf_counter()
                done[key] = _map_point(model, b, keys, variant, tau, sh, ss)
                rows.append(dict(method=method, scene=scene, variant=variant, tau=tau, sigma_heading=sh,
                                 sigma_speed=ss, n=b.size, nll=done[key][0], fallback=done[key][1]))
                print(f"{method} {scene} {key}: nll {done[key][0]:.3f} fallback {done[key][1]:.4f} "
                      f"({time.perf_counter() - t0:.0f} s)", flush=True)
            return done[key][0]

        sh_grid, ss_grid = MAP_SIGMAS
        at = (1, 1)
        while True:
            near = [(i, j) for i in range(max(at[0] - 1, 0), min(at[0] + 2, len(sh_grid)))
                    for j in range(max(at[1] - 1, 0), min(at[1] + 2, len(ss_grid)))]
            nxt = min(near, key=lambda ij: run("walk", MAP_TAU0, sh_grid[ij[0]], ss_grid[ij[1]]))
            if nxt == at:
                break
            at = nxt
        best = (sh_grid[at[0]], ss_grid[at[1]])
        tau = min(MAP_TAUS, key=lambda t: run("walk", t, *best))
        run("constant", tau, *best)
    return rows


def _grid_md(df, value="nll") -> list[str]:
    """sigma_heading rows x sigma_speed columns of one (method, scene, variant, tau)."""
    piv = df.pivot_table(index="sigma_heading", columns="sigma_speed", values=value)
    head = "| sigma_heading \\\\ sigma_speed | " + " | ".join(f"{c:g}" for c in piv.columns) + " |"
    lines = [head, "|---" * (len(piv.columns) + 1) + "|"]
    best = piv.values.min()
    for sh, r in piv.iterrows():
        cells = [("**%.3f**" if v == best else "%.3f") % v for v in r.values]
        lines.append(f"| {sh:g} | " + " | ".join(cells) + " |")
    return lines


def chosen(df) -> pd.DataFrame:
    """The grid point of smallest validation NLL per (method, scene) (the reference rows excluded)."""
    df = df[df.method != SAME]
    return df.loc[df.groupby(["method", "scene"], sort=False)["nll"].idxmin()]


def report(df, seconds, load) -> str:
    md = ["# Sampler calibration on the validation splits", "",
          f"Written by `python experiments/calibrate_samplers.py` in {seconds:.0f} s (load average at the start "
          f"{load}). Criterion: KDE NLL (Trajectron++, Scott bandwidth, clipped at -20) of {SAMPLES} samples per "
          f"agent at p = {HORIZON}, mean over the agents of the validation split, seed {SEED}; lower is better. "
          "Per test scene S the validation split holds only the other sequences (leave-one-scene-out); `all` is "
          "every validation file, the setting of `pfmap predict`. The test splits are not read. Every grid point "
          "is in `results/calibration.csv`.", ""]
    if df.method.isin(MAP_METHODS + STEP_METHODS).any():
        md += [f"pfmap's map sampler and pfmap_plus's step sampler are calibrated on every {MAP_STRIDE}th validation "
               "sample (a subsample, for time: each map grid point redraws the maps and the 20 walks of every "
               "sample; the map sampler by a coordinate search, below); cvm on every validation sample.", ""]
    ch = chosen(df)
    md += ["## Chosen", "", "mix: the fraction of the samples that are matched futures (pfmap_plus's mixture, "
           "methods/mixture.py; empty for the other samplers).", "",
           "| method | scene | variant | tau | sigma_heading | sigma_speed | mix | n | val NLL |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in ch.itertuples():
        md.append(f"| {r.method} | {r.scene} | {r.variant} | {'' if pd.isna(r.tau) else f'{r.tau:g}'} | "
                  f"{r.sigma_heading:g} | {r.sigma_speed:g} | {'' if pd.isna(r.mix) else f'{r.mix:g}'} | {r.n} | "
                  f"{r.nll:.3f} |")
    md += ["", "## Alternatives (best validation NLL of each)", "", "| method | scene | alternative | val NLL |",
           "|---|---|---|---|"]
    for (m, s), g in df[df.method != SAME].groupby(["method", "scene"], sort=False):
        mixed = g[g.mix.fillna(0) > 0]
        g = g[g.mix.fillna(0) == 0]
        for v, gv in g.groupby("variant", sort=False):
            md.append(f"| {m} | {s} | {v}{' (noisy steps alone, mix 0)' if len(mixed) else ''} | "
                      f"{gv['nll'].min():.3f} |")
        if len(mixed):
            md.append(f"| {m} | {s} | mixture (mix > 0, walk) | {mixed['nll'].min():.3f} |")
            md.append(f"| {m} | {s} | matched futures alone (mix 1) | {mixed[mixed.mix == 1]['nll'].min():.3f} |")
        if m in GRID_METHODS:
            z = g[(g.sigma_heading == min(SIGMAS)) & (g.sigma_speed == min(SIGMAS)) & (g.variant == "constant")]
            md.append(f"| {m} | {s} | nearly deterministic ({min(SIGMAS)}, {min(SIGMAS)}) | {z['nll'].min():.3f} |")
    mixed = df[df.mix.fillna(0) > 0]
    if len(mixed):
        md += ["", "## Mixture weight (pfmap_plus)", "",
               "Best validation NLL over the step noise at each mix (mix 0: the noisy-steps grid below; "
               "fallback: fraction of the matched slots without a match, filled by step samples).", "",
               "| method | scene | " + " | ".join(f"mix {x:g}" for x in [0.0] + MIXES) + " | fallback at 1 |",
               "|---" * (len(MIXES) + 4) + "|"]
        for (m, s), g in df[df.method.isin(STEP_METHODS)].groupby(["method", "scene"], sort=False):
            by = g.groupby(g.mix.fillna(0))["nll"].min()
            fb = g[g.mix == 1]["fallback"].max()
            md.append(f"| {m} | {s} | " + " | ".join(f"{by.get(x, np.nan):.3f}" for x in [0.0] + MIXES)
                      + f" | {fb:.4f} |")
    same = df[df.method == SAME]
    if len(same):
        md += ["", "## The same validation windows (pfmap_plus's subsample)", "",
               "cvm's chosen noisy-CV sampler (its table, CVM_NOISE) drawn on the windows the step methods are "
               "calibrated on, beside their best without and with the mixture (val NLL, lower is better):", "",
               "| scene | n | noisy CV (cvm's table) | " + " | ".join(
                   f"{m} mix 0 | {m} chosen" for m in STEP_METHODS) + " |",
               "|---|---|---|" + "---|---|" * len(STEP_METHODS)]
        for r in same.itertuples():
            cells = []
            for m in STEP_METHODS:
                g = df[(df.method == m) & (df.scene == r.scene)]
                cells += [f"{g[g.mix.fillna(0) == 0]['nll'].min():.3f}", f"{g['nll'].min():.3f}"]
            md.append(f"| {r.scene} | {r.n} | {r.nll:.3f} | " + " | ".join(cells) + " |")
    md += ["", "## Grids", ""]
    grids = df[df.method.isin(GRID_METHODS) & (df.mix.fillna(0) == 0)]
    for (m, s, v), g in grids.groupby(["method", "scene", "variant"], sort=False):
        md += [f"### {m}, {s}, {v}{' (mix 0)' if m in STEP_METHODS else ''}", ""] + _grid_md(g) + [""]
    maps = df[df.method.isin(MAP_METHODS)]
    if len(maps):
        fell = maps.loc[maps.groupby("scene", sort=False)["nll"].idxmin()]
        md += ["### map sampler: every point of the coordinate search", "",
               "Walks that fell back to a straight line at the chosen point: " + ", ".join(
                   f"{r.scene} {r.fallback:.2%}" for r in fell.itertuples()) + ".", "",
               "fallback: fraction of sampled walks that did not arrive (straight line instead).", "",
               "| method | scene | variant | tau | sigma_heading | sigma_speed | n | val NLL | fallback |",
               "|---|---|---|---|---|---|---|---|---|"]
        for r in maps.itertuples():
            md.append(f"| {r.method} | {r.scene} | {r.variant} | {r.tau:g} | {r.sigma_heading:g} | "
                      f"{r.sigma_speed:g} | {r.n} | {r.nll:.3f} | {r.fallback:.4f} |")
        md.append("")
    return "\n".join(md) + "\n"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--methods", default="cvm,pfmap,pfmap_plus")
    ap.add_argument("--resume", action="store_true", help="reuse the map points already in calibration.csv")
    args = ap.parse_args()
    want = [m for m in args.methods.split(",") if m]
    t0 = time.perf_counter()
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    window = WindowConfig(pred_len=HORIZON)
    batches = val_batches(window)
    rows = []
    old = OUT / "calibration.csv"
    prev = pd.read_csv(old) if old.exists() else None
    if "cvm" in want:
        rows += calibrate_cvm(batches)
    for m in MAP_METHODS:
        if m in want:
            rows += calibrate_map(m, batches, window, prev if args.resume else None)
    for m in STEP_METHODS:
        if m in want:
            rows += calibrate_steps(m, batches, window)
    df = pd.DataFrame(rows, columns=COLUMNS)
    if prev is not None:  # keep the rows of methods not rerun (the step methods' run rewrites SAME)
        rerun = set(want) | ({SAME} if set(want) & set(STEP_METHODS) else set())
        df = pd.concat([prev[~prev["method"].isin(rerun)].reindex(columns=COLUMNS), df], ignore_index=True)
    OUT.mkdir(exist_ok=True)
    df.to_csv(OUT / "calibration.csv", index=False, float_format="%.5g")
    (OUT / "calibration.md").write_text(report(df, time.perf_counter() - t0, load))
    ch = chosen(df)
    print(ch.to_string(index=False))
    cv = ch[ch.method == "cvm"]
    code = {None if r.scene == "all" else r.scene: (r.variant, r.sigma_heading, r.sigma_speed) for r in cv.itertuples()}
    print("CVM_NOISE in the code", "matches" if code == CVM_NOISE or cv.empty else "DOES NOT match", "this choice:")
    print(code)
    for m in MAP_METHODS:
        mp = ch[ch.method == m]
        code = {None if r.scene == "all" else r.scene: (r.variant, r.tau, r.sigma_heading, r.sigma_speed)
                for r in mp.itertuples()}
        if code:
            print(f"MAP_SAMPLER[{m!r}] in the code", "matches" if code == MAP_SAMPLER[m] else "DOES NOT match", code)
    for m in STEP_METHODS:
        mp = ch[ch.method == m]
        code = {None if r.scene == "all" else r.scene: (r.variant, r.sigma_heading, r.sigma_speed)
                for r in mp.itertuples()}
        if code:
            print(f"STEP_NOISE[{m!r}] in the code", "matches" if code == STEP_NOISE[m] else "DOES NOT match", code)
            mixes = {None if r.scene == "all" else r.scene: float(r.mix) for r in mp.itertuples()}
            print(f"MIX[{m!r}] in the code", "matches" if mixes == MIX.get(m) else "DOES NOT match", mixes)


if __name__ == "__main__":
    main()
