"""Stage: gradient-based tuning of the map weights with optax.

The paper fixes its weights by hand and names that as its weakness; here every one of
them is a leaf of ``MapParams`` and is fitted by gradient descent through a
differentiable relaxation of the whole per-query predictor.

  ``batches``  training / validation queries and their leave-one-out candidates (host)
  ``loss``     the soft predictor, the reparametrisation, the pure loss and optax step
  ``fitting``  ``fit``: the loop with validation early stopping, ``TuneConfig``, ``FitResult``
  ``motion``   ``pfmap_plus`` through the soft path with a stop action (``experiments/tune_motion.py``)

The core never imports this stage, and this stage never imports the harness.
"""
from pfmap_jax.tune.batches import EXCLUDE_RULES, POOLED, TuneBatch, loo_candidates, prepare, scene_tuple
from pfmap_jax.tune.fitting import FitResult, TuneConfig, ade_fde, fit, hard_predict
from pfmap_jax.tune.loss import (
    DEFAULT_TAU,
    POS_FLOOR,
    SOFT_STEPS,
    W0_UNIT,
    RawParams,
    check_supported,
    constrain,
    make_loss,
    make_optimizer,
    make_step,
    predict_one_soft,
    unconstrain,
)

__all__ = [
    "DEFAULT_TAU",
    "EXCLUDE_RULES",
    "FitResult",
    "POOLED",
    "POS_FLOOR",
    "RawParams",
    "SOFT_STEPS",
    "TuneBatch",
    "TuneConfig",
    "W0_UNIT",
    "ade_fde",
    "check_supported",
    "constrain",
    "fit",
    "hard_predict",
    "loo_candidates",
    "make_loss",
    "make_optimizer",
    "make_step",
    "predict_one_soft",
    "prepare",
    "scene_tuple",
    "unconstrain",
]
