"""Run the benchmark (batch 256, 1024, 4096) and the timed five-scene evaluation.

    python experiments/bench.py [--no-eval] [--out results] [--only matching|evaluation]

Writes results/bench.json and results/bench.md (see ``pfmap_jax.harness.bench``; the
``matching`` section: ``pfmap_jax.harness.bench_matching``). ``--only matching`` reruns just
the matching section (brute / fast / exact_pruned at the full univ database, about 5 minutes
on the 2-core machine) and replaces it in an existing bench.json, keeping every other key
(``scaling_db`` is written by ``experiments/scaling_db.py``). ``--only evaluation`` likewise
reruns just the timed five-scene evaluation (twice in one process, a few minutes).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pfmap_jax.harness import bench as b, bench_matching, bench_report


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "results"))
    ap.add_argument("--no-eval", action="store_true", help="skip the five-scene evaluation of every method, twice (several minutes)")
    ap.add_argument("--batches", default="256,1024,4096")
    ap.add_argument("--gpu-note", default=None, help="markdown paragraph with an optional GPU figure")
    ap.add_argument("--only", choices=["matching", "evaluation"], default=None, help="rerun one section into an existing bench.json")
    args = ap.parse_args(argv)
    say = lambda s: print(s, file=sys.stderr, flush=True)  # noqa: E731
    old = Path(args.out) / "bench.json"
    prev = json.loads(old.read_text()) if old.is_file() else {}
    if args.only == "matching":
        res = dict(prev, matching=bench_matching.bench_matching(progress=say))
    if args.only == "evaluation":
        res = dict(prev, evaluation=b.time_evaluation())
    if args.only:
        bench_report.write(res, Path(args.out), gpu_note=args.gpu_note)
        print(bench_report.to_markdown(res, args.gpu_note))
        return
    cfg = b.BenchConfig(batches=tuple(int(x) for x in args.batches.split(",")))
    res = b.run_bench(cfg, progress=say)
    res["matching"] = bench_matching.bench_matching(progress=say)
    if "scaling_db" in prev:  # written by experiments/scaling_db.py
        res["scaling_db"] = prev["scaling_db"]
    if not args.no_eval:
        print("evaluation, twice ...", file=sys.stderr, flush=True)
        res["evaluation"] = b.time_evaluation()
    bench_report.write(res, Path(args.out), gpu_note=args.gpu_note)
    print(bench_report.to_markdown(res, args.gpu_note))


if __name__ == "__main__":
    main()
