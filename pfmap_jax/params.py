"""Tunable parameters (array pytree) and static configuration of the feature map.

``MapParams`` holds every number of section 3.2 that could be tuned (Table 1 and the
text), as float arrays, so it is a pytree that ``optax`` can update. ``MapConfig`` holds
what fixes shapes or switches code paths (grid, horizon, number of candidates, which terms
of eq. 13 are on, the readings of ambiguous rules); it is hashable and meant to be a static
argument of ``jax.jit``.

Candidates beyond the paper's three (Table 3 ablates 1..5 candidates, but only
30, 15, 10 and 0.30, 0.15, 0.10 are given): both weight lists follow the harmonic
pattern that reproduces the paper's three exactly, ``w_c = w_1 / c``:
candidate weights 30, 15, 10, 7.5, 6 and destination weights 0.30, 0.15, 0.10, 0.075, 0.06.
"""
from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from pfmap_jax.errors import DataError, check_choice
from pfmap_jax.grid import GridConfig

K_MAX = 5  # most candidates any configuration may use (Table 3 goes to 5)
OBSTACLE_RULES = ("touch", "centre")
LINEARITY_RULES = ("band", "cone")
DMIN_REFERENCES = ("neighbours", "agent")
DCS_RULES = ("symmetric", "recent")
NEIGHBOUR_REGIONS = ("all", "centred", "ahead")  # maps.region

TERM_NAMES = (
    "neighbours",  # phi_in (with Imp of eqs. 1-2)
    "obstacles",  # phi_o = -inf (carried by ``FeatureMap.passable``)
    "candidates",  # phi_c
    "destination",  # phi_d = +inf (carried by ``FeatureMap.target_ij``)
    "linearity",  # phi_l (P-factor)
    "speed",  # phi_v (E-factor)
    "min_distance",  # phi_dmin (N-factor)
)
ALL_TERMS = frozenset(TERM_NAMES)
PERSONALITY_TERMS = frozenset({"linearity", "speed", "min_distance"})


class MapParams(NamedTuple):
    """Every tunable number of the feature map; all leaves are float arrays.

    Shapes: scalars ``[]`` except ``cand_w [K_MAX]`` and ``dest_w [K_MAX + 1]``.
    """

    w0: jax.Array  # []  initial cell value (Table 1: 5; the worked example's 10 loses)
    cand_w: jax.Array  # [K_MAX]  phi_c weight of candidate c (30, 15, 10, then 30/c)
    nbr_scale: jax.Array  # []  the 3 of phi_in
    nbr_decay: jax.Array  # []  the 0.1 of phi_in (weight 0.1^(f-t) of step t)
    dest_w: jax.Array  # [K_MAX + 1]  ws_1..ws_K_MAX then wcs (eq. 14)
    mu: jax.Array  # []  phi_l value (+20)
    nu: jax.Array  # []  phi_v value (+10)
    eta: jax.Array  # []  phi_dmin value (-10)
    cost_scale: jax.Array  # []  scale of the weight -> step cost transform (path stage)


def default_params(dtype=jnp.float32) -> MapParams:
    """The paper's values (Table 1), with the documented harmonic extension to 5 candidates."""
    c = jnp.arange(1, K_MAX + 1, dtype=dtype)
    cand_w = (30.0 / c).at[:3].set(jnp.array([30.0, 15.0, 10.0], dtype))
    ws = (0.30 / c).at[:3].set(jnp.array([0.30, 0.15, 0.10], dtype))
    f = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    return MapParams(
        w0=f(5.0),
        cand_w=cand_w.astype(dtype),
        nbr_scale=f(3.0),
        nbr_decay=f(0.1),
        dest_w=jnp.concatenate([ws, jnp.array([0.80], dtype)]).astype(dtype),
        mu=f(20.0),
        nu=f(10.0),
        eta=f(-10.0),
        cost_scale=f(1.0),
    )


@dataclasses.dataclass(frozen=True)
class MapConfig:
    """Static (hashable) configuration of the feature map.

    Attributes:
      grid: cell geometry (35 x 18 cells of 0.2 m by default).
      horizon: p, predicted steps (8 or 12); sets ``D_cs`` and the phi_v radius ``v * p``.
      n_candidates: k, how many candidates phi_c and eq. 14 use (1..K_MAX; paper 3).
      terms: which terms of eq. 13 are on (names in ``TERM_NAMES``).
      normalise_destination: eq. 14 divided by the sum of the weights used (METHOD
        reading; the paper's weights sum to 1.35). ``False`` gives the literal sum,
        taken in the agent frame (origin at the current position), where it scales the
        weighted displacement by the weight sum.
      dt: seconds per step (2.5 Hz data: 0.4); ``Imp`` uses speeds in m/s.
      obstacle_rule: "touch" (default) blocks every cell whose square, grown by
        ``obstacle_margin``, meets a segment or a circle, so that an 8-connected path can
        never slip diagonally through a wall; "centre" blocks cells whose centre lies
        within ``cell/2 + obstacle_margin`` of a segment or inside a circle grown by
        ``obstacle_margin``.
      obstacle_margin: metres added around obstacles (default 0).
      linearity_rule: how ``Linearity(i, j)`` of phi_l is measured against the line from
        the start to the destination (length ``L``): "band" (default) is the lateral
        deviation divided by ``L`` (the paper's ``dx = |desx - orix|``, the same chord
        measure as the personality ``l``), so the +mu cells form a band of half-width
        ``l * L / 100`` along the segment; "cone" divides by the cell's own distance along
        the line, a wedge of half-angle ``atan(l / 100)``. In both the deviation is that
        of the nearest point of the cell (0 for the cells the line crosses).
      dmin_reference: "neighbours" (default; figure 5f: cells within ``d`` of a
        neighbour's last seen position get eta) or "agent" (the paper's phi_d formula literally: cells within
        ``d`` of the central agent's current position).
      dcs_rule: how eq. 14's ``D_cs`` is read. "symmetric" (default, the paper's "symmetric
        starting point"): the observed start reflected through the current position and
        scaled to the horizon, i.e. the mean observed velocity continued for p steps.
        "recent" (a measured deviation, see results/): the mean of the last ``dcs_steps``
        observed displacements continued for p steps (``dcs_steps=1`` is the
        constant-velocity end point).
      dcs_steps: displacements averaged by ``dcs_rule="recent"``.
      neighbour_region: which of the K nearest neighbours the map (phi_in, phi_dmin) and
        the personal distance ``d`` use (``maps.region``): "all" (default, today's rule and
        Table 2's), "centred" (docs/method.md s.2's 7 m x 3.5 m rectangle centred on the agent;
        ``d`` from the same rectangle over the observed window) or "ahead" (the rectangle
        ahead, the map's own area). The matching descriptor is not affected.
    """

    grid: GridConfig = GridConfig()
    horizon: int = 12
    n_candidates: int = 3
    terms: frozenset = ALL_TERMS
    normalise_destination: bool = True
    dt: float = 0.4
    obstacle_rule: str = "touch"
    obstacle_margin: float = 0.0
    linearity_rule: str = "band"
    dmin_reference: str = "neighbours"
    dcs_rule: str = "symmetric"
    dcs_steps: int = 2
    neighbour_region: str = "all"

    def __post_init__(self):
        terms = frozenset(self.terms)
        unknown = terms - ALL_TERMS
        if unknown:
            raise DataError(f"unknown map terms {sorted(unknown)}; known: {TERM_NAMES}")
        object.__setattr__(self, "terms", terms)
        if not 1 <= self.n_candidates <= K_MAX:
            raise DataError(f"n_candidates must be in 1..{K_MAX}, got {self.n_candidates}")
        if self.horizon < 1:
            raise DataError(f"horizon must be >= 1, got {self.horizon}")
        for name, allowed in (("obstacle_rule", OBSTACLE_RULES), ("linearity_rule", LINEARITY_RULES),
                              ("dmin_reference", DMIN_REFERENCES), ("dcs_rule", DCS_RULES),
                              ("neighbour_region", NEIGHBOUR_REGIONS)):
            check_choice(name, getattr(self, name), allowed)
        if self.dcs_steps < 1:
            raise DataError(f"dcs_steps must be >= 1, got {self.dcs_steps}")
        if self.dt <= 0:
            raise DataError(f"dt must be > 0, got {self.dt}")
        if self.obstacle_margin < 0:
            raise DataError(f"obstacle_margin must be >= 0, got {self.obstacle_margin}")

    def on(self, name: str) -> bool:
        """Whether term ``name`` is switched on."""
        if name not in ALL_TERMS:
            raise DataError(f"unknown map term {name!r}; known: {TERM_NAMES}")
        return name in self.terms

    def without(self, *names: str) -> "MapConfig":
        """This configuration with terms ``names`` switched off (for ablations).

        ``"personality"`` stands for linearity, speed and min_distance together (Table 4).
        """
        drop = set()
        for n in names:
            if n == "personality":
                drop |= PERSONALITY_TERMS
            elif n in ALL_TERMS:
                drop.add(n)
            else:
                raise DataError(f"unknown map term {n!r}; known: {TERM_NAMES} or 'personality'")
        return dataclasses.replace(self, terms=self.terms - drop)

    def replace(self, **changes) -> "MapConfig":
        return dataclasses.replace(self, **changes)
