"""Stage: the motion kernels of ``pfmap_plus`` (issue 11): where and when the agent walks.

  ``kinematics``  the speed model: velocity (with the group co-motion blend), heading, the
                  speed profile ``u_j = |v| r^kappa max(1 - decel j, 0)`` and its distances ``s(t)``
  ``goal``        the goal bowl (terminal cost) and the per-agent grid scale
  ``walk``        a polyline walked at a cumulative-distance profile, stopping at its end

Every kernel is written for ONE agent with explicit array arguments (no parameter pytree),
so the model (``motion_model``), the tuner and samplers share them; vmap at the boundary.
"""
from pfmap_jax.motion.goal import GOAL_MODES, grid_scale, pinned_cost, terminal_cost
from pfmap_jax.motion.kinematics import (blended_velocity, group_weights, kinematic_profile, safe_norm,
                                         speed_profile, straightness)
from pfmap_jax.motion.walk import EXTEND_RULES, walk_at_profile

__all__ = [
    "EXTEND_RULES",
    "GOAL_MODES",
    "blended_velocity",
    "grid_scale",
    "group_weights",
    "kinematic_profile",
    "pinned_cost",
    "safe_norm",
    "speed_profile",
    "straightness",
    "terminal_cost",
    "walk_at_profile",
]
