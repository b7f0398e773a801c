"""Stage: the harness, host-side work around the methods (pandas, files, timing, figures).

metrics, distribution, collisions, categories, checks, agent_scores (per-agent scores),
evaluate, predict, score, sections, bench, bench_matching, bench_report, plots, fit_report.
Only the light modules are imported here; ``bench``, ``plots`` and ``fit_report`` (SciPy,
matplotlib) are imported where they are used."""
from pfmap_jax.harness.agent_scores import world_future
from pfmap_jax.harness.evaluate import COLUMNS, Evaluation, average_rows, format_table
from pfmap_jax.harness.metrics import SUCCESS_RADIUS, SUCCESS_STEP, summarize
from pfmap_jax.harness.predict import predict_file

__all__ = [
    "COLUMNS",
    "Evaluation",
    "SUCCESS_RADIUS",
    "SUCCESS_STEP",
    "average_rows",
    "format_table",
    "predict_file",
    "summarize",
    "world_future",
]
