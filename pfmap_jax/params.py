"""Tunable parameters (array pytree) and static configuration of the feature map.

``MapParams``: every number of section 3.2 that could be tuned, as float arrays (a pytree
``optax`` can update). ``MapConfig``: what fixes shapes or switches code paths, hashable (a
static argument of ``jax.jit``). Candidates beyond the paper's three follow its harmonic
pattern ``w_c = w_1 / c``: weights 30, 15, 10, 7.5, 6 and 0.30, 0.15, 0.10, 0.075, 0.06."""
from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from pfmap_jax.errors import DataError, check_choice
from pfmap_jax.grid import GridConfig

K_MAX = 5  # most candidates any configuration may use (Table 3 goes to 5)
DCS_RULES = ("symmetric", "recent")
NEIGHBOUR_REGIONS = ("all", "centred")  # maps.region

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
    """Static (hashable) configuration of the feature map (docs/method.md gives the readings).

    Attributes:
      grid: cell geometry (35 x 18 cells of 0.2 m). horizon: p (sets ``D_cs`` and phi_v's
        radius). n_candidates: k of phi_c and eq. 14 (paper 3). terms: eq. 13's terms on.
      normalise_destination: eq. 14 divided by its weight sum (False: the literal sum).
      dt: seconds per step (0.4). obstacle_margin: metres by which every cell's square is grown
        before testing it against the obstacles (a cell is blocked when its square meets one).
      dcs_rule, dcs_steps: eq. 14's ``D_cs``, "symmetric" (the mean observed velocity
        continued) or "recent" (the last ``dcs_steps`` displacements continued).
      neighbour_region: which neighbours phi_in, phi_dmin and ``d`` use (``maps.region``):
        "all" or "centred" (docs/method.md s.2's rectangle)."""

    grid: GridConfig = GridConfig()
    horizon: int = 12
    n_candidates: int = 3
    terms: frozenset = ALL_TERMS
    normalise_destination: bool = True
    dt: float = 0.4
    obstacle_margin: float = 0.0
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
        for name, allowed in (("dcs_rule", DCS_RULES), ("neighbour_region", NEIGHBOUR_REGIONS)):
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
