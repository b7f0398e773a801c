"""``pfmap methods``: list the available methods, or (``--options``) every ``--set`` key.

An option without a fixed default takes its value from a per-scene table (chosen on the
validation splits); ``--options`` says which value, scene by scene, instead of "unset".
"""
from __future__ import annotations

import click

from pfmap_jax.methods import available
from pfmap_jax.methods.mixture import MIX
from pfmap_jax.methods.noisy_cv import CVM_NOISE
from pfmap_jax.methods.noisy_steps import STEP_NOISE
from pfmap_jax.methods.options import describe
from pfmap_jax.methods.velocity_table import VELOCITY_KEYS, VELOCITY_LOSO, VELOCITY_POOLED
from pfmap_jax.methods.pfmap import MAP_SAMPLER
from pfmap_jax.methods.plus import (CONTINUOUS, KINEMATIC_LOSO, KINEMATIC_POOLED, MEMORY_KEYS, MEMORY_LOSO, PLUS_DEFAULTS,
                                    PLUS_LOSO, PLUS_POOLED)

SCENE_TABLES = "per test scene (`pfmap evaluate`), else the row chosen on every validation file (`pfmap predict`)"


def by_scene(rows: dict) -> str:
    """{scene or None: value} -> e.g. '0.01 (eth, hotel, zara1, zara2), 0.005 (univ), 0.01 without a scene';
    one value everywhere -> '0.01 on every scene and without one'."""
    named = {s: v for s, v in rows.items() if s is not None}
    vals = list(dict.fromkeys(named.values()))
    show = (lambda v: f"{v:g}") if all(isinstance(v, (int, float)) for v in rows.values()) else str
    if len(set(rows.values())) == 1:
        return f"{show(vals[0])} on every scene and without one"
    parts = [f"{show(v)} ({', '.join(s for s, w in named.items() if w == v)})" for v in vals]
    return ", ".join(parts) + (f", {show(rows[None])} without a scene" if None in rows else "")


def unset_defaults() -> dict:
    """What each option without a fixed default takes, in words, from the method's tables."""
    out = {}
    for key in CONTINUOUS:
        plus = {**{s: r[key] for s, r in PLUS_LOSO.items()}, None: PLUS_POOLED[key]}
        text = f"pfmap_plus: {by_scene(plus)} (a --params file replaces the table)"
        if key in KINEMATIC_POOLED:
            kin = {**{s: r[key] for s, r in KINEMATIC_LOSO.items()}, None: KINEMATIC_POOLED[key]}
            text += f"; kinematic: {by_scene(kin)}"
        out[key] = (f"the leave-one-scene-out table (methods/plus.py, results/motion_selection.md), "
                    f"{SCENE_TABLES}: {text}")
    samplers = {"cvm": (CVM_NOISE, ("noise", "sigma_heading", "sigma_speed"))}
    for m, table in MAP_SAMPLER.items():
        samplers[m] = (table, ("noise", "tau", "sigma_heading", "sigma_speed"))
    for m, table in STEP_NOISE.items():
        samplers[m] = (table, ("noise", "sigma_heading", "sigma_speed"))
    for key in ("noise", "sigma_heading", "sigma_speed", "tau"):
        per = [f"{m}: {by_scene({s: row[names.index(key)] for s, row in table.items()})}"
               for m, (table, names) in samplers.items() if key in names]
        out[key] = f"the calibrated sampler table (results/calibration.md), {SCENE_TABLES}: {'; '.join(per)}"
    out["mix"] = (f"the calibrated table (methods/mixture.py, results/calibration.md), {SCENE_TABLES}: "
                  + "; ".join(f"{m}: {by_scene(t)}" for m, t in MIX.items()))
    for key in VELOCITY_KEYS:
        rows = {**{s: r[key] for s, r in VELOCITY_LOSO.items()}, None: VELOCITY_POOLED[key]}
        out[key] = (f"the velocity table (methods/velocity_table.py, results/tracker_noise.md), {SCENE_TABLES}: "
                    f"{by_scene({s: (int(v) if isinstance(v, bool) else v) for s, v in rows.items()})}")
    for key in MEMORY_KEYS:
        rows = {s: r[key] for s, r in MEMORY_LOSO.items()}
        out[key] = ("read only with a memory: the memory table (methods/plus.py, results/memory_selection.md) "
                    f"per test scene with `pfmap evaluate --memory auto`: {by_scene(rows)}; "
                    "with `pfmap predict --memory`, the row that wins the memory's self-check")
    out["workers"] = "every CPU"
    out["dest_w"] = "the paper's 0.30, 0.15, 0.10 then wcs 0.80"
    return out


@click.command("methods")
@click.option("--options", "show_options", is_flag=True,
              help="list every --set KEY=VALUE option: allowed values, default, help and the methods that read it")
def command(show_options):
    """List the available methods (or their options)."""
    if show_options:
        click.echo(describe({"pfmap_plus": dict(PLUS_DEFAULTS)}, unset=unset_defaults()))
        return
    for name, desc in sorted(available().items()):
        click.echo(f"{name:10s} {desc}")
