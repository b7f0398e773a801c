"""Warm start: the first `pfmap evaluate` process (cold caches), a second process (warm caches), a
second process with JAX's compilation cache alone (``PFMAP_NO_AOT=1``: no kernel executables;
after a process of its own has warmed that cache, since the kernels compile under other module
names with and without ``aot/``),
and the warm in-process time of a second `evaluate()` call, default methods, p = 12.

    python experiments/warm_start.py [--out results]

All in one run, against a fresh cache folder (``PFMAP_CACHE_DIR`` set to a temporary
folder: the user's own cache is never touched). The third process also times what a disk cache
of databases and matchers could save: building the five leave-one-out databases and their
matchers (with warm compilation). Writes results/warm_start.json and the ``warm_start`` section of
results/bench.md (the rest of that file is experiments/bench.py's).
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

TARGET = 1.5  # second process <= 1.5 x the warm in-process time

IN_PROCESS = r"""
import json, sys, time
t0 = time.perf_counter(); c0 = time.process_time()
from pfmap_jax.cli import cache
from pfmap_jax.data.database import build_database
from pfmap_jax.data.readers import SCENES
from pfmap_jax.data.windows import WindowConfig
from pfmap_jax.harness.evaluate import evaluate
from pfmap_jax import memo
from pfmap_jax.matching.candidates import matcher_for
cache.enable()
out = {"import_s": time.perf_counter() - t0}
w = WindowConfig(pred_len=12)
t, c = time.perf_counter(), time.process_time()
dbs = [build_database(s, w) for s in SCENES]
out["databases_s"], out["databases_cpu_s"] = time.perf_counter() - t, time.process_time() - c
t, c = time.perf_counter(), time.process_time()
for d in dbs:
    matcher_for(d)
out["matchers_s"], out["matchers_cpu_s"] = time.perf_counter() - t, time.process_time() - c
for call in ("first", "second"):
    memo.clear_all()  # the second call computes every prediction again (no per-batch cache)
    t, c = time.perf_counter(), time.process_time()
    ev = evaluate(["linear", "cvm", "sim1", "simk", "pfmap", "pfmap_plus"], list(SCENES), [12], progress=False)
    out[call + "_s"], out[call + "_cpu_s"] = time.perf_counter() - t, time.process_time() - c
out["avg_ade"] = {r.method: r.ade for r in ev.table[ev.table.scene == "avg"].itertuples()}
print(json.dumps(out))
"""


def child(args: list[str], env: dict) -> dict:
    """Run one Python child; its wall and CPU seconds (``os.wait4``) and stdout."""
    with tempfile.TemporaryFile("w+") as fo, tempfile.TemporaryFile("w+") as fe:
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        proc = subprocess.Popen([sys.executable, *args], env=env, stdout=fo, stderr=fe, text=True)
        _, status, ru = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        fo.seek(0), fe.seek(0)
        out, err = fo.read(), fe.read()
    if os.waitstatus_to_exitcode(status):
        raise SystemExit(f"child failed: {err.strip()[-2000:]}")
    return {"wall_s": wall, "cpu_s": ru.ru_utime + ru.ru_stime, "peak_rss_mib": ru.ru_maxrss / 1024,
            "load_before": load, "stdout": out}


def to_markdown(res: dict) -> str:
    p1, p2, ip = res["first_process"], res["second_process"], res["in_process"]
    p3 = res["second_process_no_aot"]
    ratio, ratio_cpu = p2["wall_s"] / ip["second_s"], p2["cpu_s"] / ip["second_cpu_s"]
    ok = "meets" if ratio <= TARGET else "misses"
    dbm = ip["databases_s"] + ip["matchers_s"]
    return "\n".join([
        "## Warm start (`experiments/warm_start.py`)",
        "",
        "`pfmap evaluate` with the default methods on the five scenes at p = 12, each a fresh process, "
        "against a fresh cache folder. The machine is shared (load average "
        f"{p1['load_before']:.1f} / {p2['load_before']:.1f} / {p3['load_before']:.1f} / "
        f"{res['in_process_run']['load_before']:.1f} at the start of the four reported runs on "
        f"{res['cpus']} CPUs), so wall times are noisy; CPU seconds (user + system) beside them.",
        "",
        "| run | wall s | CPU s |",
        "|---|---|---|",
        f"| first process (cold cache) | {p1['wall_s']:.1f} | {p1['cpu_s']:.1f} |",
        f"| second process (warm cache) | {p2['wall_s']:.1f} | {p2['cpu_s']:.1f} |",
        f"| second process, JAX's compilation cache only (`PFMAP_NO_AOT=1`, after one such process warmed it) "
        f"| {p3['wall_s']:.1f} | {p3['cpu_s']:.1f} |",
        f"| second `evaluate()` call in one process (warm) | {ip['second_s']:.1f} | {ip['second_cpu_s']:.1f} |",
        "",
        f"- second process / warm in-process = {ratio:.2f} wall, {ratio_cpu:.2f} CPU (target <= {TARGET:g}: {ok}).",
        f"- first process / second process = {p1['wall_s'] / p2['wall_s']:.2f} wall, "
        f"{p1['cpu_s'] / p2['cpu_s']:.2f} CPU: what the two caches save.",
        f"- second process without / with the kernels' executables (`aot/`, `pfmap_jax.executables`) = "
        f"{p3['wall_s'] / p2['wall_s']:.2f} wall, {p3['cpu_s'] / p2['cpu_s']:.2f} CPU: what skipping tracing and "
        "lowering saves beyond JAX's cache.",
        f"- a disk cache of databases and matchers could save at most their build time in a warm process: "
        f"{ip['databases_s']:.1f} s databases + {ip['matchers_s']:.1f} s matchers = {dbm:.1f} s wall "
        f"({ip['databases_cpu_s'] + ip['matchers_cpu_s']:.1f} CPU s), {dbm / p2['wall_s']:.0%} of the second "
        "process; not built (reading them back is not free, and the cache would need keys by data, protocol "
        "and code version).",
        f"- importing the package: {ip['import_s']:.1f} s.",
        "",
    ])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(ROOT / "results"))
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "PYTHONPATH": str(ROOT), "PFMAP_CACHE_DIR": str(Path(tmp) / "cache"),
               "PFMAP_NO_CACHE": ""}
        cli = ["-c", "from pfmap_jax.cli import main; main()", "evaluate", "--quiet", "--out", str(Path(tmp) / "o")]
        runs = {}
        # the kernels compile under other module names with and without aot/, so JAX's cache is
        # warmed for the run without it by a process of its own first (not reported)
        for name in ("first_process", "second_process", "first_process_no_aot", "second_process_no_aot"):
            runs[name] = child(cli, {**env, "PFMAP_NO_AOT": "1"} if name.endswith("no_aot") else env)
            print(f"{name}: {runs[name]['wall_s']:.1f} s", file=sys.stderr, flush=True)
        ip = child(["-c", IN_PROCESS], env)
        runs["in_process"] = json.loads(ip.pop("stdout").strip().splitlines()[-1])
        runs["in_process_run"] = ip
    for r in runs.values():
        r.pop("stdout", None)
    res = {"cpus": os.cpu_count(), **runs}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "warm_start.json").write_text(json.dumps(res, indent=1) + "\n")
    md = to_markdown(res)
    set_section(out / "bench.md", "warm_start", md)
    print(md)


if __name__ == "__main__":
    main()
