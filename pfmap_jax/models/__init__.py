"""Stage: the two predictors, side by side.

  ``common``    what both return and read: ``Prediction``, ``Diagnostics``, ``LocalForecast``,
                the constant-velocity fallback, the parameter files
  ``pfmap``     the paper's model: matched candidates, destination, personality map, shortest path
  ``plus``      ``pfmap_plus``: goal bowl, scaled map, speed profile, the path walked at s(t)
  ``sharding``  ``pfmap``'s jitted chunks over a device mesh, streamed in chunks

Each model's ``predict_batch`` is its definition for B queries (one query is a batch of one);
``predict_chunk`` is it jitted, and ``PFMap`` / ``MotionModel`` bind it to its parameters on
the host.
"""
from pfmap_jax.models.common import Diagnostics, LocalForecast, Prediction
from pfmap_jax.models.pfmap import ModelConfig, PFMap
from pfmap_jax.models.plus import MotionConfig, MotionModel, MotionParams

__all__ = ["Diagnostics", "LocalForecast", "ModelConfig", "MotionConfig", "MotionModel", "MotionParams", "PFMap",
           "Prediction"]
