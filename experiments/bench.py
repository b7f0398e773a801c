"""Run the benchmark (batch 256, 1024, 4096) and the timed five-scene evaluation.

    python experiments/bench.py [--no-eval] [--out results]

Writes results/bench.json and results/bench.md (see ``pfmap_jax.harness.bench``).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pfmap_jax.harness import bench as b, bench_report


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "results"))
    ap.add_argument("--no-eval", action="store_true", help="skip the five-scene evaluation (about 3-4 minutes)")
    ap.add_argument("--batches", default="256,1024,4096")
    ap.add_argument("--gpu-note", default=None, help="markdown paragraph with an optional GPU figure")
    args = ap.parse_args(argv)
    cfg = b.BenchConfig(batches=tuple(int(x) for x in args.batches.split(",")))
    res = b.run_bench(cfg, progress=lambda s: print(s, file=sys.stderr, flush=True))
    if not args.no_eval:
        print("evaluation, twice ...", file=sys.stderr, flush=True)
        res["evaluation"] = b.time_evaluation()
    bench_report.write(res, Path(args.out), gpu_note=args.gpu_note)
    print(bench_report.to_markdown(res, args.gpu_note))


if __name__ == "__main__":
    main()
