"""``pfmap predict`` on Grand Central (1.25 Hz, 456k rows): wall time, CPU time, peak memory, and
the split between host work (read, resample, guard, windows, write) and the method's own share
(build its database and matcher, predict).

    python experiments/predict_gc.py [--plus-fraction 0.02] [--out results]

Each run is its own ``pfmap predict`` process (``python -c "from pfmap_jax.cli import main; main()"``,
the console script's entry point, on this checkout); peak RSS and CPU seconds come from
``os.wait4``. ``cvm`` runs on the whole file; ``pfmap_plus`` on the first ``--plus-fraction``
of its frames (the whole file is about 774k windows: hours on a 2-core machine), which is
enough for the ratio of wall time to the method's share. The compilation cache is off
(``--no-cache``) so that each run pays what a first run pays. Writes results/predict_gc.md and
results/predict_gc.json.
"""
from __future__ import annotations

import argparse
import gzip
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GC = ROOT / "pfmap_jax" / "data" / "gc" / "grand_central.txt.gz"
LINE = re.compile(r"wrote predictions for (\d+) windows \((\d+) rows\) to .* in ([\d.]+) s: host ([\d.]+) s "
                  r"\(read ([\d.]+), windows ([\d.]+), write ([\d.]+) overlapped\), method ([\d.]+) s \(build ([\d.]+), "
                  r"predict ([\d.]+)\)")
TARGET_S, TARGET_MIB, TARGET_RATIO = 15.0, 2048.0, 1.5


def run_predict(args: list[str]) -> dict:
    """One ``pfmap --no-cache predict ...`` process: its figures (exits if it fails). Peak RSS
    and CPU seconds are the child's own (``os.wait4``)."""
    cmd = [sys.executable, "-c", "from pfmap_jax.cli import main; main()", "--no-cache", "predict", *args]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryFile("w+") as fo, tempfile.TemporaryFile("w+") as fe:
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, env=env, stdout=fo, stderr=fe, text=True)
        _, status, ru = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        fo.seek(0), fe.seek(0)
        out, err = fo.read(), fe.read()
    if os.waitstatus_to_exitcode(status):
        raise SystemExit(f"pfmap predict failed: {err.strip()}")
    m = LINE.search(out)
    if m is None:
        raise SystemExit(f"unexpected output: {out!r}")
    n, rows, total, host, read, windows, write, method, build, predict = (float(x) for x in m.groups())
    return {"args": args, "wall_s": wall, "cpu_s": ru.ru_utime + ru.ru_stime, "peak_rss_mib": ru.ru_maxrss / 1024,
            "windows": int(n), "rows": int(rows), "in_process_s": total, "host_s": host, "read_s": read,
            "windows_s": windows, "write_s": write, "method_s": method, "build_s": build, "predict_s": predict,
            "load_before": load0, "load_after": os.getloadavg()[0],
            "notes": [ln for ln in err.splitlines() if ln.strip()]}


def prefix(fraction: float, path: Path) -> int:
    """The first ``fraction`` of Grand Central's frames, as a text file; returns its rows."""
    with gzip.open(GC, "rt") as fh:
        lines = fh.read().splitlines()
    frames = sorted({int(float(ln.split()[0])) for ln in lines})
    last = frames[max(0, int(len(frames) * fraction) - 1)]
    keep = [ln for ln in lines if int(float(ln.split()[0])) <= last]
    path.write_text("\n".join(keep) + "\n")
    return len(keep)


def to_markdown(res: dict) -> str:
    c, p = res["cvm"], res["pfmap_plus"]
    ok = lambda b: "meets" if b else "misses"  # noqa: E731
    ratio = p["wall_s"] / p["method_s"]
    return "\n".join([
        "# `pfmap predict` on Grand Central",
        "",
        f"Written by `experiments/predict_gc.py`. Machine: {res['cpus']} CPUs shared with other jobs (load average "
        f"{c['load_before']:.1f} at the start of the cvm run, {p['load_before']:.1f} of the pfmap_plus run), so wall "
        "times are noisy; CPU seconds (user + system of the process) beside them. Each run is a fresh `pfmap "
        "--no-cache predict` process on the 1.25 Hz file with `--fps 1.25` (resampled to 2.5 Hz inside each "
        "track), peak RSS from `getrusage`.",
        "",
        "| run | windows | wall s | CPU s | peak RSS MiB | host s (read / windows / write, overlapped) | method s (build / predict) |",
        "|---|---|---|---|---|---|---|",
        *(f"| {name} | {r['windows']} | {r['wall_s']:.1f} | {r['cpu_s']:.1f} | {r['peak_rss_mib']:.0f} | "
          f"{r['host_s']:.1f} ({r['read_s']:.1f} / {r['windows_s']:.1f} / {r['write_s']:.1f}) | "
          f"{r['method_s']:.1f} ({r['build_s']:.1f} / {r['predict_s']:.1f}) |"
          for name, r in (("cvm, whole file", c), (f"pfmap_plus, first {res['plus_fraction']:.0%} of the frames", p))),
        "",
        f"- cvm on the whole file: {c['wall_s']:.1f} s wall (target <= {TARGET_S:g} s: {ok(c['wall_s'] <= TARGET_S)}; "
        f"{c['cpu_s']:.1f} CPU s), peak RSS {c['peak_rss_mib']:.0f} MiB (target <= {TARGET_MIB:.0f}: "
        f"{ok(c['peak_rss_mib'] <= TARGET_MIB)}). Wall time includes starting Python and importing JAX "
        f"({c['wall_s'] - c['in_process_s']:.1f} s here).",
        f"- pfmap_plus: wall / the method's own share (build + predict) = {ratio:.2f} (target <= {TARGET_RATIO:g}: "
        f"{ok(ratio <= TARGET_RATIO)}); host work {p['host_s']:.1f} s of {p['wall_s']:.1f} s.",
        "",
    ])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(ROOT / "results"))
    ap.add_argument("--plus-fraction", type=float, default=0.02)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cvm = run_predict(["--input", str(GC), "--fps", "1.25", "--method", "cvm", "--out", str(tmp / "cvm.csv")])
        print(f"cvm: {cvm['wall_s']:.1f} s, {cvm['peak_rss_mib']:.0f} MiB", file=sys.stderr, flush=True)
        part = tmp / "gc_part.txt"
        rows = prefix(args.plus_fraction, part)
        plus = run_predict(["--input", str(part), "--fps", "1.25", "--method", "pfmap_plus",
                         "--out", str(tmp / "plus.csv")])
        print(f"pfmap_plus: {plus['wall_s']:.1f} s", file=sys.stderr, flush=True)
    res = {"cpus": os.cpu_count(), "plus_fraction": args.plus_fraction, "plus_rows": rows, "cvm": cvm,
           "pfmap_plus": plus}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "predict_gc.json").write_text(json.dumps(res, indent=1) + "\n")
    (out / "predict_gc.md").write_text(to_markdown(res))
    print(to_markdown(res))


if __name__ == "__main__":
    main()
