"""Stage: the harness, host-side work around the model (pandas, files, timing, figures).

  ``metrics``     ADE, FDE and GLMP success rates
  ``evaluate``    every method on the leave-one-out test sets -> a metric table
  ``predict``     ``pfmap predict``: a user's own track file -> a CSV of predictions
  ``bench``       per-stage timings against the SciPy / NumPy references
  ``bench_report``  the markdown report of a bench run
  ``plots``       figures 5 and 10 (matplotlib)
  ``fit_report``  the parameter JSON and loss curve of ``pfmap tune`` (matplotlib)

Only the light modules are imported here; ``bench``, ``plots`` and ``fit_report`` (SciPy,
matplotlib) are imported where they are used.
"""
from pfmap_jax.harness.evaluate import COLUMNS, Evaluation, average_rows, format_table, world_future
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
