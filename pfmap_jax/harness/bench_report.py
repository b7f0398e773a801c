"""``results/bench.md``: the markdown report of a ``bench.run_bench`` result, and the files.

Host-side; formatting only (the measurements are ``bench``).
"""
from __future__ import annotations

import json
from pathlib import Path

from pfmap_jax.harness.sections import keep_sections


def _us(s: float) -> str:
    return f"{s * 1e6:.1f}"


def to_markdown(res: dict, gpu_note: str | None = None) -> str:
    """results/bench.md from a ``run_bench`` result (plus ``evaluation`` when present)."""
    mi = res["machine"]
    lines = [
        "# Benchmark",
        "",
        f"Machine: {mi['platform']}, {mi['cpus']} CPUs, JAX {mi['jax']}, devices {', '.join(mi['devices'])}.",
        f"Queries: scene `{res['config']['scene']}` test split ({res['scene_test_queries']} queries, tiled when a "
        f"batch is larger), horizon {res['config']['horizon']}; database {res['database_size']} structures; "
        f"grid {res['grid'][0]} x {res['grid'][1]}; predictor chunk {res['chunk']}, "
        f"chunks run on {res.get('predictor_workers', 1)} threads.",
        "",
        "Compile time is apart from run time (jitted stages: AOT `lower().compile()` timed; run = best of "
        f"{res['config']['repeats']} steady-state calls with `block_until_ready`; host-loop stages: first call "
        "minus steady state). The machine is shared with other jobs, so wall times are noisy: every timing is "
        "best-of-n, and process CPU time (`time.process_time`, all threads) is recorded beside wall time in "
        "bench.json.",
        "Peak memory: `resource.getrusage` max RSS of the process (monotone: the peak of the run so far).",
        "",
        "## Stages (microseconds per query, steady state; compile seconds in brackets)",
        "",
        "| batch | matching | map | relaxation | path+resample | predictor | predictor q/s | peak RSS MiB |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for b, r in res["batches"].items():
        cells = [f"{_us(r[k]['s_per_query'])} ({r[k]['compile_s']:.1f})" for k in
                 ("matching", "map", "relaxation", "path", "predictor")]
        lines.append(f"| {b} | " + " | ".join(cells) + f" | {r['queries_per_s']:.0f} | {r['peak_rss_mib']:.0f} |")
    lines += _relaxation_lines(res) + _evaluation_lines(res.get("evaluation"))
    lines += matching_lines(res)
    if gpu_note:
        lines += ["", "## GPU (optional)", "", gpu_note]
    return "\n".join(lines) + "\n"


def _relaxation_lines(res: dict) -> list:
    """The two tables of the relaxation against SciPy and NumPy."""
    lines = [
        "",
        "## Relaxation against the references (same cost maps)",
        "",
        "JAX: batched Bellman-Ford to convergence. SciPy: `scipy.sparse.csgraph.dijkstra`, one call per query, "
        "graph build included, every query of the batch. NumPy: heapq Dijkstra of `pfmap_jax/path/reference.py` on a "
        "subsample, extrapolated per query. Distances asserted equal to 1e-4 relative (and the same "
        "unreachable cells).",
        "",
        "| batch | JAX us/query | sweeps (max) | SciPy us/query | NumPy us/query (n) | speedup vs SciPy "
        "(wall / CPU) | speedup vs NumPy (wall / CPU) | max rel err SciPy / NumPy |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for b, r in res["batches"].items():
        lines.append(
            f"| {b} | {_us(r['relaxation']['s_per_query'])} | {r['relaxation']['max_iterations']} | "
            f"{_us(r['scipy']['s_per_query'])} | {_us(r['numpy']['s_per_query'])} ({r['numpy']['queries']}) | "
            f"{r['speedup_vs_scipy']:.1f}x / {r['speedup_vs_scipy_cpu']:.1f}x | "
            f"{r['speedup_vs_numpy']:.0f}x / {r['speedup_vs_numpy_cpu']:.0f}x | "
            f"{r['scipy']['max_rel_err']:.1e} / {r['numpy']['max_rel_err']:.1e} |"
        )
    lines += [
        "",
        "## The host API on every CPU (`relax_batch`) against SciPy on as many processes",
        "",
        "`relax_batch(cost, target, workers=W)`: the batch in W chunks, each a call of the same jitted relaxation "
        "(in sub-blocks of 64 grids, which measured best for concurrent calls; a single call uses 128), "
        "issued from W threads (on the CPU backend one call spends much of its time splitting small loop "
        "fusions across the thread pool; independent calls run side by side). Asserted bit-equal to the single "
        "call above (distances and sweep counts). SciPy (W processes): the same per-query `dijkstra` loop split "
        "over W worker processes (threads would not help: the loop holds the GIL), timing the transfer of cost "
        "maps and distances but not the workers' start-up; the like-for-like ratio.",
        "",
        "| batch | W | JAX threads us/query | speedup vs SciPy loop | SciPy W processes us/query | "
        "speedup vs SciPy W processes | speedup vs NumPy |",
        "|---|---|---|---|---|---|---|",
    ]
    for b, r in res["batches"].items():
        rt = r["relaxation_threads"]
        sp_us = _us(r["scipy_procs"]["s_per_query"]) if "scipy_procs" in r else "not run"
        sp_x = f"{r['speedup_threads_vs_scipy_procs']:.1f}x" if "scipy_procs" in r else "-"
        lines.append(
            f"| {b} | {rt['workers']} | {_us(rt['s_per_query'])} | {r['speedup_threads_vs_scipy']:.1f}x | "
            f"{sp_us} | {sp_x} | "
            f"{r['speedup_threads_vs_numpy']:.0f}x |"
        )
    return lines


def _evaluation_lines(ev: dict | None) -> list:
    """The whole-evaluation section (none without ``ev``)."""
    if not ev:
        return []
    return [
        "",
        f"## Whole evaluation (five scenes, horizon {ev['horizon']}, methods {', '.join(ev['methods'])})",
        "",
        "`evaluate(...)` timed twice in one process: the first run compiles and builds the databases and "
        "their indices, the second reuses them, the compiled code and the cached windows. Every per-batch "
        "cache (`memo.IdentityCache`: descriptors, matches, scoring inputs, fingerprints) is emptied before "
        "each run, so the second computes every prediction and score again.",
        "",
        f"- first run: {ev['first_s']:.1f} s; **second run: {ev['second_s']:.1f} s** "
        f"({ev['samples']} test samples)",
        "- per method, second run (prediction only): "
        + ", ".join(f"{k} {v:.2f} s" for k, v in ev["second_per_method_s"].items()),
        f"- the rest of the second run, host work (windows, databases, matchers, metrics): "
        f"{ev['second_s'] - sum(ev['second_per_method_s'].values()):.1f} s",
        f"- peak RSS: {ev['peak_rss_mib']:.0f} MiB",
        "- average ADE/FDE: " + ", ".join(
            f"{k} {ev['avg_ade'][k]:.3f}/{ev['avg_fde'][k]:.3f}" for k in ev["avg_ade"]),
    ]


def matching_lines(res: dict) -> list:
    """The ``matching`` and ``scaling_db`` sections (when present) as markdown lines."""
    lines = []
    mt = res.get("matching")
    if mt:
        lines += ["", f"## Matching at the full {mt['scene']} database ({mt['n_structures']} structures, "
                      f"{mt['n_queries']} test queries, k = {mt['k']})", "",
                  f"Same queries, same run, {mt['repeats']} interleaved rounds, medians "
                  "(`pfmap_jax.harness.bench_matching`).", "",
                  "| mode | delta | us/query | x brute | recall@k | exact | scored | computed | replayed |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for name in [n for n in mt if isinstance(mt[n], dict)]:
            r = mt[name]
            d = "" if name != "fast" and not name.startswith("fast_") else f"{r.get('delta', '')}"
            lines.append(f"| {name} | {d} | {r['s_per_query'] * 1e6:.1f} | {r['ratio_to_brute']:.2f} | "
                         f"{r['recall_at_k']:.3f} | {r['exact_equal']} | {r['fraction_scored']:.3f} | "
                         f"{r['fraction_computed']:.3f} | {r['replayed_fraction']:.3f} |")
    rows = res.get("scaling_db")
    if rows:
        lines += ["", "## Matching against database size (`experiments/scaling_db.py`, one process per size)", "",
                  "| structures | method | us/query | peak RSS MiB | queries |", "|---|---|---|---|---|"]
        lines += [f"| {r['n_structures']} | {r['method']} | {r['s_per_query'] * 1e6:.1f} | {r['peak_rss_mib']:.0f} | "
                  f"{r.get('n_queries', '')} |" for r in rows]
    return lines


def write(res: dict, out: Path, gpu_note: str | None = None) -> None:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench.json").write_text(json.dumps(res, indent=1, default=float))
    # the sections other scripts own (experiments/warm_start.py) survive a rerun of the bench
    (out / "bench.md").write_text(keep_sections(out / "bench.md", to_markdown(res, gpu_note)))
