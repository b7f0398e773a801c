"""What ``--samples 20`` costs: the five-scene evaluation at p = 12 of cvm, pfmap and
pfmap_plus, deterministic and with K = 20 samples, each a fresh ``pfmap --no-cache evaluate``
process on the full test splits (issue 12's target: the sampled run takes <= 10x the
deterministic run's wall time, with peak memory under 6 GiB).

    python experiments/sampling_cost.py [--out results] [--samples 20]

Wall seconds, CPU seconds (user + system of the child) and peak RSS (``os.wait4``) of each
process; both pay the same start-up and compilation (the compilation cache is off). Writes
results/sampling_cost.json and the ``sampling_cost`` section of results/distribution.md.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from pfmap_jax.harness.sections import set_section  # noqa: E402

METHODS = "cvm,pfmap,pfmap_plus"
TARGET_RATIO, TARGET_GIB = 10.0, 6.0


def run(extra: list[str]) -> dict:
    """One ``pfmap --no-cache evaluate`` process: wall s, CPU s, peak RSS MiB (exits if it fails)."""
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-c", "from pfmap_jax.cli import main; main()", "--no-cache", "evaluate",
               "--methods", METHODS, "--horizon", "12", "--quiet", "--out", out, *extra]
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        load = os.getloadavg()
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        err = proc.stderr.read()
        if os.waitstatus_to_exitcode(status) != 0:
            sys.exit(f"{' '.join(cmd)} failed:\n{err[-2000:]}")
    return {"args": extra, "wall_s": wall, "cpu_s": usage.ru_utime + usage.ru_stime,
            "peak_rss_mib": usage.ru_maxrss / 1024.0, "load_at_start": list(load)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(ROOT / "results"))
    ap.add_argument("--samples", type=int, default=20)
    args = ap.parse_args()
    out = Path(args.out)
    det = run([])
    print(f"deterministic: {det['wall_s']:.1f} s, {det['peak_rss_mib']:.0f} MiB", flush=True)
    smp = run(["--samples", str(args.samples)])
    print(f"samples {args.samples}: {smp['wall_s']:.1f} s, {smp['peak_rss_mib']:.0f} MiB", flush=True)
    wall_x, cpu_x = smp["wall_s"] / det["wall_s"], smp["cpu_s"] / det["cpu_s"]
    gib = smp["peak_rss_mib"] / 1024.0
    res = {"methods": METHODS.split(","), "horizon": 12, "samples": args.samples, "deterministic": det,
           "sampled": smp, "wall_ratio": wall_x, "cpu_ratio": cpu_x,
           "targets": {"wall_ratio": TARGET_RATIO, "peak_gib": TARGET_GIB}}
    (out / "sampling_cost.json").write_text(json.dumps(res, indent=1) + "\n")
    verdict = lambda ok: "meets" if ok else "misses"  # noqa: E731
    body = "\n".join([
        "## What sampling costs (`experiments/sampling_cost.py`)",
        "",
        f"`pfmap --no-cache evaluate --methods {METHODS} --horizon 12` on the five full test splits, each a "
        f"fresh process (start-up and compilation included in both), with and without `--samples "
        f"{args.samples}`. Load average at the start: {det['load_at_start'][0]:.1f} and "
        f"{smp['load_at_start'][0]:.1f} on {os.cpu_count()} CPUs.",
        "",
        "| run | wall s | CPU s | peak RSS MiB |",
        "|---|---|---|---|",
        f"| deterministic | {det['wall_s']:.1f} | {det['cpu_s']:.1f} | {det['peak_rss_mib']:.0f} |",
        f"| --samples {args.samples} | {smp['wall_s']:.1f} | {smp['cpu_s']:.1f} | {smp['peak_rss_mib']:.0f} |",
        "",
        f"- sampled / deterministic: {wall_x:.2f}x wall, {cpu_x:.2f}x CPU (target <= {TARGET_RATIO:g}x: "
        f"{verdict(wall_x <= TARGET_RATIO)}).",
        f"- peak memory of the sampled run: {gib:.2f} GiB (target < {TARGET_GIB:g} GiB: {verdict(gib < TARGET_GIB)}).",
    ])
    set_section(out / "distribution.md", "sampling_cost", body)
    print(body)


if __name__ == "__main__":
    main()
