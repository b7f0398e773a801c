"""Matching against database size, 10^4 to 10^6 structures of real data (issue 14 item 2).

    python experiments/scaling_db.py [--out results] [--cache DIR] [--sizes 10000,100000,1000000]
                                     [--queries 2048] [--queries-1e6 1024] [--repeats 3] [--report-only]

A stress test of the matching modes, not an accuracy figure. How each database is made:

* Pool: every window (protocol sgan, f = 8, p = 12) of every bundled ETH/UCY scene
  (``data/eth_ucy/all/*.txt``, complete files) and of Grand Central
  (``pfmap_jax/data/gc/grand_central.txt.gz``, 1.25 Hz, resampled to 2.5 Hz inside each
  track by ``tracks.to_model_rate``, never extrapolated), described with the package's
  descriptor (``similarity.batch_descriptors``, as ``database.from_batch`` does).
* Mirror images: the same structures with y -> -y in the agent frame (observed track and
  neighbours negated in y, descriptors recomputed). Rotations would only duplicate
  structures (the descriptors live in the agent frame).
* Queries: ``--queries`` pool structures drawn at random (seed 0) and held out of every
  database (their mirror images too), the same at every size; ``--queries-1e6`` of them at
  10^6 (fewer, because brute force there costs about 10 ms a query on this machine).
* Sizes: 10^4 and 10^5 are uniform random subsets (seed 1) of the rest of the pool;
  10^6 a uniform random subset of the rest of the pool plus its mirror images.
  The counts (per source, originals against mirrored) are written to ``scaling_db_info.json``.

Each size is measured in its own process (``--measure N``) so that its peak resident set
(VmHWM: loading its database, building the index, every mode) is its own.
Timing: ``harness.bench_matching.time_modes`` (compile call, then interleaved rounds, median).
Writes ``scaling_db.csv``, ``scaling_db.png``, ``scaling_db_info.json``, the ``scaling_db``
rows of ``bench.json`` and the database section of ``scaling.md`` (via ``scaling.py``).
"""
from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from pfmap_jax.data.readers import data_root, file_stem, read_trajectories
from pfmap_jax.data.formats import read_tracks
from pfmap_jax.data.rates import to_model_rate
from pfmap_jax.data.windows import WindowConfig, iter_windows
from pfmap_jax.harness import bench_report
from pfmap_jax.harness.bench_matching import MODES, time_modes
from pfmap_jax.matching import build_matcher, similarity

ROOT = Path(__file__).resolve().parents[1]
GC = ROOT / "pfmap_jax" / "data" / "gc" / "grand_central.txt.gz"
WINDOW = WindowConfig(pred_len=12)
CHUNK = 32768


def _descriptors(b):
    """Descriptors of a batch and of its mirror image (y -> -y in the agent frame)."""
    pad = CHUNK - b.size  # one shape for the jitted descriptor: pad, then cut
    obs = np.concatenate([b.obs, np.repeat(b.obs[:1], pad, axis=0)])
    nbr = np.concatenate([b.nbr, np.repeat(b.nbr[:1], pad, axis=0)])
    mask = np.concatenate([b.nbr_mask, np.repeat(b.nbr_mask[:1], pad, axis=0)])
    flip = np.array([1.0, -1.0], np.float32)
    d = np.asarray(similarity.descriptors(obs, nbr, mask), np.float32)[: b.size]
    m = np.asarray(similarity.descriptors(obs * flip, nbr * flip, mask), np.float32)[: b.size]
    return d, m


def make_pool(cache: Path):
    """pool.npy, mirror.npy [P, D] and the per-source counts (cached)."""
    if (cache / "pool.json").is_file():
        return json.loads((cache / "pool.json").read_text())
    tables = [(file_stem(p), read_trajectories(p)) for p in sorted((data_root() / "all").glob("*.txt"))]
    gc, info = to_model_rate(read_tracks(GC, fps=1.25))  # the README: every 20th video frame, 1.25 Hz
    tables.append(("grand_central_2p5hz", gc))
    parts, mparts, src = [], [], []
    for stem, df in tables:
        t, n = time.perf_counter(), 0
        for b in iter_windows(df, WINDOW, chunk=CHUNK, name=stem):
            if b.size:
                d, m = _descriptors(b)
                parts.append(d)
                mparts.append(m)
                n += b.size
        src.append([stem, n])
        print(f"  {stem}: {n} windows ({time.perf_counter() - t:.0f} s)", file=sys.stderr, flush=True)
    cache.mkdir(parents=True, exist_ok=True)
    np.save(cache / "pool.npy", np.concatenate(parts))
    np.save(cache / "mirror.npy", np.concatenate(mparts))
    meta = {"sources": src, "pool": int(sum(n for _, n in src)), "window": "protocol sgan, f=8, p=12",
            "gc_resampling": " ".join(info.notes)}
    (cache / "pool.json").write_text(json.dumps(meta, indent=1))
    return meta


def make_sizes(cache: Path, sizes, n_queries: int, meta: dict) -> dict:
    """queries.npy and db_{n}.npy for every size; how each was made."""
    pool = np.load(cache / "pool.npy", mmap_mode="r")
    P = len(pool)
    rng = np.random.default_rng(0)
    held = np.sort(rng.choice(P, n_queries, replace=False))
    np.save(cache / "queries.npy", np.asarray(pool[held]))
    rest = np.setdiff1d(np.arange(P), held)
    rng = np.random.default_rng(1)
    made = {}
    for n in sizes:
        if n <= len(rest):
            idx = np.sort(rng.choice(rest, n, replace=False))
            np.save(cache / f"db_{n}.npy", np.asarray(pool[idx]))
            made[str(n)] = f"uniform random subset (seed 1) of the {len(rest)} pool structures left after the queries"
        else:
            both = np.concatenate([rest, P + rest])  # P + i: the mirror image of pool structure i
            if n > len(both):
                raise SystemExit(f"{n} structures asked, pool + mirror images hold {len(both)}")
            idx = np.sort(rng.choice(both, n, replace=False))
            mirror = np.load(cache / "mirror.npy", mmap_mode="r")
            db = np.concatenate([np.asarray(pool[idx[idx < P]]), np.asarray(mirror[idx[idx >= P] - P])])
            np.save(cache / f"db_{n}.npy", db)
            made[str(n)] = (f"uniform random subset (seed 1) of the {len(both)} pool structures left after the "
                            f"queries and their mirror images: {int((idx < P).sum())} originals, "
                            f"{int((idx >= P).sum())} mirrored")
    return dict(meta, queries=f"{n_queries} pool structures (seed 0), held out of every database with their "
                              "mirror images", sizes=made)


def peak_rss_mib() -> float:
    """Peak resident set of this process's own memory (VmHWM, MiB). Not ``getrusage``'s max
    RSS, which Linux carries across exec: a child would report its parent's peak."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def measure(cache: Path, n: int, n_queries: int, repeats: int) -> list:
    """Rows of one size, in this process (its peak RSS is the size's own)."""
    db = np.load(cache / f"db_{n}.npy")
    q = np.load(cache / "queries.npy")[:n_queries]
    t = time.perf_counter()
    m = build_matcher(db)
    build_s = time.perf_counter() - t
    res = time_modes(m, q, repeats=repeats)
    res.pop("_wall_s")
    rss = peak_rss_mib()
    return [{"n_structures": n, "method": name, "s_per_query": r["s_per_query"], "peak_rss_mib": rss,
             "ratio_to_brute": r["ratio_to_brute"], "recall_at_k": r["recall_at_k"], "exact_equal": r["exact_equal"],
             "fraction_scored": r["fraction_scored"], "fraction_computed": r["fraction_computed"],
             "replayed_fraction": r["replayed_fraction"], "n_queries": len(q), "index_build_s": build_s,
             "delta": r.get("delta", "")} for name, r in res.items() if name in MODES]


def slope(df, method):
    d = df[df.method == method]
    return float(np.polyfit(np.log(d.n_structures), np.log(d.s_per_query), 1)[0])


def plot(df, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 4.2))
    for mth in MODES:
        d = df[df.method == mth]
        ax[0].loglog(d.n_structures, d.s_per_query * 1e6, "o-", label=f"{mth} (slope {slope(df, mth):.2f})")
    d = df[df.method == "brute"]
    x0, x1, y0 = d.n_structures.min(), d.n_structures.max(), d.s_per_query.iloc[0] * 1e6
    ax[0].loglog([x0, x1], [y0, y0 * x1 / x0], "k--", lw=0.8, label="linear")
    ax[0].set(xlabel="structures in the database", ylabel="us per query (median)", title="matching time")
    ax[1].semilogx(d.n_structures, d.peak_rss_mib, "o-")
    ax[1].set(xlabel="structures in the database", ylabel="peak RSS of the process (MiB)", title="memory (one process per size)")
    for a in ax:
        a.grid(True, which="both", lw=0.3)
    ax[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(ROOT / "results"))
    ap.add_argument("--cache", default="/tmp/pfmap_scaling_db", help="pool and databases (.npy), not results")
    ap.add_argument("--sizes", default="10000,100000,1000000")
    ap.add_argument("--queries", type=int, default=2048)
    ap.add_argument("--queries-1e6", type=int, default=1024, help="queries at sizes of 10^6 and more")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--measure", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--report-only", action="store_true", help="rewrite the reports from scaling_db.csv")
    args = ap.parse_args(argv)
    cache = Path(args.cache)
    if args.report_only:
        write_reports(Path(args.out))
        return
    if args.measure is not None:  # one size, in this process
        nq = args.queries_1e6 if args.measure >= 1_000_000 else args.queries
        print(json.dumps(measure(cache, args.measure, nq, args.repeats)))
        return
    sizes = [int(x) for x in args.sizes.split(",")]
    print("pool ...", file=sys.stderr, flush=True)
    info = make_sizes(cache, sizes, args.queries, make_pool(cache))
    rows = []
    for n in sizes:
        print(f"size {n} ...", file=sys.stderr, flush=True)
        cmd = [sys.executable, __file__, "--measure", str(n), "--cache", str(cache), "--queries", str(args.queries),
               "--queries-1e6", str(args.queries_1e6), "--repeats", str(args.repeats)]
        rows += json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.splitlines()[-1])
        print(pd.DataFrame(rows).tail(3).to_string(index=False), file=sys.stderr, flush=True)
    out = Path(args.out)
    df = pd.DataFrame(rows)
    df.to_csv(out / "scaling_db.csv", index=False, float_format="%.6g")
    (out / "scaling_db_info.json").write_text(json.dumps(info, indent=1))
    write_reports(out)
    print(df.to_string(index=False))


def write_reports(out: Path):
    """scaling_db.png, bench.json's scaling_db rows (and bench.md) and scaling.md from
    scaling_db.csv (``--report-only``: after another script rewrote bench.json)."""
    df = pd.read_csv(out / "scaling_db.csv")
    plot(df, out / "scaling_db.png")
    rows = df.to_dict("records")
    bench = out / "bench.json"
    res = json.loads(bench.read_text()) if bench.is_file() else {}
    res["scaling_db"] = [{"n_structures": int(r["n_structures"]), "method": str(r["method"]),
                          "s_per_query": float(r["s_per_query"]), "peak_rss_mib": float(r["peak_rss_mib"]),
                          "n_queries": int(r["n_queries"]), "ratio_to_brute": float(r["ratio_to_brute"]),
                          "recall_at_k": float(r["recall_at_k"])} for r in rows]
    if "machine" in res:  # a bench.json of experiments/bench.py: its markdown too
        bench_report.write(res, out)
    else:
        bench.write_text(json.dumps(res, indent=1, default=float))
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import scaling  # noqa: E402  (experiments/ is on sys.path when run as a script)

    scaling.main(["--report-only", "--out", str(out)])


if __name__ == "__main__":
    main()
