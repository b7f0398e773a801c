"""Stage: the motion kernels of ``pfmap_plus``: where and when the agent walks.

  ``kinematics``  the speed model: velocity (with the group co-motion blend), heading, the
                  speed profile ``u_j = |v| r^kappa max(1 - decel j, 0)`` and its distances ``s(t)``
  ``goal``        the goal bowl (terminal cost) and the per-agent grid scale
  ``pace``        a polyline walked at a cumulative-distance profile, stopping at its end

Every kernel is written for ONE agent with explicit array arguments (no parameter pytree),
so the model (``models.plus``), the tuner and samplers share them; vmap at the boundary.
"""
from pfmap_jax.motion.goal import GOAL_MODES, grid_scale, pinned_cost, terminal_cost
from pfmap_jax.motion.kinematics import (blended_velocity, group_weights, kinematic_profile,
                                         speed_profile, straightness)
from pfmap_jax.motion.pace import EXTEND_RULES, walk_at_profile

__all__ = [
    "EXTEND_RULES",
    "GOAL_MODES",
    "blended_velocity",
    "grid_scale",
    "group_weights",
    "kinematic_profile",
    "pinned_cost",
    "speed_profile",
    "straightness",
    "terminal_cost",
    "walk_at_profile",
]
