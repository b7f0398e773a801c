"""The velocity estimator of ``pfmap_plus``'s and ``kinematic``'s speed model per benchmark
scene (``motion.velocity``), chosen on each scene's validation split with synthetic tracker
noise by ``experiments/tracker_noise.py`` (``results/velocity_selection.csv``;
``tests/motion/test_velocity.py`` checks this table equals it). ``POOLED`` (no scene: a user's own
site, the Grand Central check) is the same rule on the five splits together.

The rows are the defaults of the speed model's options (``--set velocity=last`` and the
other keys still win); ``velocity=last`` is the last displacement, the estimator before
noise was measured.
"""
from __future__ import annotations

VELOCITY_KEYS = ("velocity", "velocity_steps", "velocity_bias", "jitter_floor", "jitter_debias")

# ---- written by experiments/tracker_noise.py (results/velocity_selection.csv); do not edit by hand
VELOCITY_LOSO = {
    "eth": {"velocity": "adaptive", "velocity_steps": 3, "velocity_bias": 0.5,
              "jitter_floor": 0.02, "jitter_debias": False},
    "hotel": {"velocity": "adaptive", "velocity_steps": 3, "velocity_bias": 0.5,
              "jitter_floor": 0.03, "jitter_debias": False},
    "univ": {"velocity": "adaptive", "velocity_steps": 3, "velocity_bias": 0.5,
              "jitter_floor": 0.02, "jitter_debias": False},
    "zara1": {"velocity": "adaptive", "velocity_steps": 3, "velocity_bias": 1.0,
              "jitter_floor": 0.02, "jitter_debias": False},
    "zara2": {"velocity": "adaptive", "velocity_steps": 3, "velocity_bias": 0.5,
              "jitter_floor": 0.02, "jitter_debias": False},
}
VELOCITY_POOLED = {"velocity": "adaptive", "velocity_steps": 3, "velocity_bias": 1.0,
                   "jitter_floor": 0.02, "jitter_debias": False}
# ---- end of the selected table


def velocity_defaults(scene: str | None) -> tuple:
    """The (key, value) option pairs of ``scene``'s row (``POOLED`` for None or a scene not in
    the table), to go before the user's options."""
    row = VELOCITY_LOSO.get(scene, VELOCITY_POOLED) if scene is not None else VELOCITY_POOLED
    return tuple((k, row[k]) for k in VELOCITY_KEYS)
