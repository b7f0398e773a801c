"""Stage: the harness, host-side work around the methods (pandas, files, timing, figures).

  ``metrics``        ADE, FDE and GLMP success rates
  ``distribution``   best-of-k and the KDE NLL of sampled predictions
  ``collisions``     TrajNet++ Col-I / Col-II; ``categories``: Types I-IV; ``checks``: their argument checks
  ``agent_scores``   the per-agent scores of a window-aligned batch (``world_future``: the truth, world frame)
  ``evaluate``       every method on the leave-one-out test sets -> a metric table
  ``predict``        ``pfmap predict``: a track file -> a file of predictions
  ``score``          ``pfmap score``: a file of predictions scored against a track file
  ``sections``       the marked sections a script owns in a results file
  ``bench``, ``bench_matching``, ``bench_report``  per-stage timings and their report
  ``plots``          figures 5 and 10 (matplotlib); ``fit_report``: ``pfmap tune``'s JSON and loss curve

Only the light modules are imported here; ``bench``, ``plots`` and ``fit_report`` (SciPy,
matplotlib) are imported where they are used.
"""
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
