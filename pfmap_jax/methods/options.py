"""Every method option (``--set KEY=VALUE``, ``Context.options``), declared once.

``OPTIONS`` is the one table (key, type, range or choices, default, help, methods). Methods
read their settings only through ``resolve(method, pairs)``, which checks every pair and fills
the defaults; ``split(methods, pairs)`` hands each method its own keys. Every problem is a
one-line ``DataError`` (unknown key with the nearest known one, bad value, a key no chosen
method reads). Later pairs win. Defaults are read from the configurations they feed."""
from __future__ import annotations

import dataclasses
import difflib
import math

from pfmap_jax.errors import DataError
from pfmap_jax.matching.candidates import DEFAULT_REPS, SIM_WEIGHTS
from pfmap_jax.matching.index import MATCH_MODES
from pfmap_jax.methods.noisy_cv import VARIANTS
from pfmap_jax.models.pfmap import PATH_SMOOTHINGS, ModelConfig
from pfmap_jax.motion.goal import GOAL_MODES
from pfmap_jax.motion.pace import EXTEND_RULES
from pfmap_jax.motion.velocity import VELOCITY_RULES
from pfmap_jax.params import DCS_RULES, K_MAX, NEIGHBOUR_REGIONS, TERM_NAMES, MapConfig

KINDS = ("int", "float", "bool", "choice", "terms", "floats")
_TRUE, _FALSE = ("1", "true", "yes", "on"), ("0", "false", "no", "off")


@dataclasses.dataclass(frozen=True)
class Option:
    """One ``--set`` key.

    kind     ``int``, ``float``, ``bool`` (1/0, true/false, yes/no, on/off), ``choice`` (one of
             ``choices``), ``terms`` (comma list of map terms, may be empty) or ``floats``
             (comma list of numbers, ``lo`` .. ``hi`` of them, each >= 0)
    lo, hi   inclusive bounds of an int or float (None: unbounded); ``lo_open``: > lo, not >=
    """

    key: str
    kind: str
    default: object
    help: str
    methods: tuple
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    choices: tuple = ()
    allow_inf: bool = False

    def allowed(self) -> str:
        """The allowed values, as the help and the error messages say them."""
        if self.kind == "bool":
            return "1 or 0"
        if self.kind == "choice":
            return " | ".join(self.choices)
        if self.kind == "terms":
            return "comma list of " + ", ".join(self.choices) + " (or empty)"
        if self.kind == "floats":
            return f"{int(self.lo)} to {int(self.hi)} comma-separated numbers >= 0"
        what = "integer" if self.kind == "int" else "number"
        if self.lo is not None and self.hi is not None:
            return f"{what} in {_num(self.lo)}..{_num(self.hi)}"
        if self.lo is not None:
            return f"{what} {'>' if self.lo_open else '>='} {_num(self.lo)}" + (" (inf allowed)" if self.allow_inf else "")
        return what

    def parse(self, value):
        """``value`` (a string from the command line, or a Python value) -> typed, or ``DataError``."""
        text = str(value).strip()
        bad = DataError(f"--set {self.key}={text}: expected {self.allowed()}")
        if self.kind == "bool":
            if isinstance(value, bool):
                return value
            if text.lower() in _TRUE:
                return True
            if text.lower() in _FALSE:
                return False
            raise bad
        if self.kind == "choice":
            if text not in self.choices:
                raise bad
            return text
        if self.kind == "terms":
            items = [t.strip() for t in text.split(",") if t.strip()]
            unknown = [t for t in items if t not in self.choices]
            if unknown:
                raise DataError(f"--set {self.key}={text}: unknown map term(s) {', '.join(unknown)}; "
                                f"expected {self.allowed()}")
            return frozenset(items)
        if self.kind == "floats":
            try:
                vals = tuple(float(v) for v in text.split(","))
            except ValueError:
                raise bad from None
            if not (self.lo <= len(vals) <= self.hi) or not all(math.isfinite(v) and v >= 0 for v in vals):
                raise bad
            return vals
        if isinstance(value, bool):
            raise bad
        try:
            num = int(text) if self.kind == "int" else float(text)
        except ValueError:
            raise bad from None
        if math.isnan(num) or (math.isinf(num) and not (self.allow_inf and num > 0)):
            raise bad
        if self.lo is not None and (num < self.lo or (self.lo_open and num == self.lo)):
            raise bad
        if self.hi is not None and num > self.hi:
            raise bad
        return num


def _num(v) -> str:
    return f"{v:g}"


_MAP, _MODEL = MapConfig(), ModelConfig()
PFMAP = ("pfmap",)  # the paper's model (with or without pfmap.PLUS_OPTIONS)
PLUS, KIN = ("pfmap_plus",), ("kinematic",)  # methods/plus.py: the motion model and its speed model
MAPS = PFMAP + PLUS
SIM = ("sim1", "simk")

OPTIONS: tuple[Option, ...] = (
    # the full model: what the map uses
    Option("terms_off", "terms", frozenset(), "map terms switched off (ablation)", MAPS, choices=TERM_NAMES),
    Option("neighbour_region", "choice", _MAP.neighbour_region,
           "the map's neighbours and personal distance d: the K nearest anywhere (all) or docs/method.md s.2's "
           "rectangle (centred)", MAPS, choices=NEIGHBOUR_REGIONS),
    Option("n_candidates", "int", _MAP.n_candidates, "candidates used by the map and eq. 14 (paper 3)", PFMAP,
           lo=1, hi=K_MAX),
    Option("match", "choice", _MODEL.match_mode,
           "matching: the paper's representatives + range search (fast) or brute force (exact)", PFMAP + SIM,
           choices=MATCH_MODES),
    Option("dest_w", "floats", None, "eq. 14's weights ws_1..ws_k then wcs (unset: the paper's; figure 11 sweep)",
           PFMAP, lo=2, hi=K_MAX + 1),
    Option("normalise_destination", "bool", _MAP.normalise_destination,
           "eq. 14 divided by the sum of its weights (0: the literal weighted sum)", PFMAP),
    Option("dcs_rule", "choice", _MAP.dcs_rule, "eq. 14's D_cs: the paper's symmetric point or recent velocity",
           PFMAP, choices=DCS_RULES),
    Option("dcs_steps", "int", _MAP.dcs_steps, "observed displacements averaged by dcs_rule=recent (and speed_match)",
           PFMAP, lo=1, hi=7),
    Option("speed_match", "bool", _MODEL.cand_speed_match, "candidates rescaled to the query's speed (deviation)",
           PFMAP),
    Option("residual", "bool", _MODEL.cand_residual,
           "candidates as the query's CVM plus each match's own deviation (deviation)", PFMAP),
    Option("smoothing", "choice", _MODEL.path_smoothing, "path: cell centres (none) or any-angle (shortcut)", MAPS,
           choices=PATH_SMOOTHINGS),
    Option("cost_temperature", "float", _MODEL.cost_temperature, "temperature of the weight -> cost transform",
           PFMAP, lo=0, lo_open=True),
    Option("cand_scale", "float", 1.0, "multiplies phi_c's candidate weights (the paper's 30/15/10)", MAPS, lo=0),
    Option("dest_scale", "float", 1.0, "multiplies eq. 14's candidate weights ws_i (not wcs)", PFMAP, lo=0),
    Option("workers", "int", None, "threads running the jitted chunks (unset: every CPU; same results)", MAPS,
           lo=1, hi=1024),
    # pfmap_plus (methods/plus.py); numbers unset: the leave-one-scene-out table (POOLED without a scene)
    Option("goal", "choice", "region", "the destination as the goal bowl (region) or a hard end at its cell (pinned)",
           PLUS, choices=GOAL_MODES),
    Option("extend", "choice", "stop", "past the path's end: stop, go on along the path or the heading", PLUS,
           choices=EXTEND_RULES),
    Option("grid_scaling", "bool", True, "metres per cell scaled per agent so that D fits", PLUS),
    Option("group", "bool", True, "the co-moving neighbours' velocity blend (group part of neighbours)", PLUS),
    Option("decel", "float", None, "speed model: linear deceleration per step", PLUS + KIN, lo=0),
    Option("kappa", "float", None, "speed model: exponent of the straightness factor r^kappa", PLUS + KIN, lo=0),
    Option("social_w", "float", None, "group term weight", PLUS, lo=0),
    Option("social_sx", "float", None, "group term spatial spread, metres", PLUS, lo=0, lo_open=True),
    Option("social_sv", "float", None, "group term relative velocity spread", PLUS, lo=0, lo_open=True),
    Option("w_goal", "float", None, "goal bowl weight (w_goal / sigma^2 per m^2)", PLUS, lo=0),
    # scene memory terms (maps/memory.py; read only with a memory: --memory); unset: methods.plus.MEMORY_LOSO
    Option("memory_w", "float", None, "memory: weight of the lane term (cells whose memory flow heads the "
           "agent's way are cheaper)", PLUS, lo=0),
    Option("memory_density_w", "float", None, "memory: weight of the density term (cells where people are "
           "are cheaper)", PLUS, lo=0),
    Option("memory_goal_w", "float", None, "memory: the goal centre's bend along the memory's agreeing flow",
           PLUS, lo=0),
    # the speed model's velocity (motion/velocity.py); unset: the table of methods/velocity_table.py
    Option("velocity", "choice", None, "speed model: the velocity estimator: the last displacement (last), the "
           "least-squares slope of the last velocity_steps steps (ls), or that slope over a window chosen from the "
           "track's own jitter (adaptive)", PLUS + KIN, choices=VELOCITY_RULES),
    Option("velocity_steps", "int", None, "speed model: the ls window, observed steps", PLUS + KIN, lo=1, hi=7),
    Option("velocity_bias", "float", None, "speed model: weight of the lag error in the adaptive window's choice",
           PLUS + KIN, lo=0),
    Option("jitter_floor", "float", None, "speed model: metres of jitter a clean track shows from its own motion, "
           "taken out of the adaptive window's noise estimate", PLUS + KIN, lo=0),
    Option("jitter_debias", "bool", None, "speed model: straightness measured net of the track's jitter",
           PLUS + KIN),
    # the samplers (``evaluate --samples K``; unset: the calibrated table of the scene,
    # noisy_cv.CVM_NOISE for cvm, pfmap.MAP_SAMPLER for pfmap, noisy_steps.STEP_NOISE and mixture.MIX for pfmap_plus)
    Option("noise", "choice", None, "sampler noise: constant per sample or a random walk over the steps",
           ("cvm",) + PFMAP + PLUS, choices=VARIANTS),
    Option("sigma_heading", "float", None, "sampler heading noise, radians", ("cvm",) + PFMAP + PLUS, lo=0),
    Option("sigma_speed", "float", None, "sampler speed noise, log-speed (log-distance for the map's goal)",
           ("cvm",) + PFMAP + PLUS, lo=0),
    Option("mix", "float", None, "fraction of the K samples that are the top matched futures (residual form; "
           "0: noisy steps only; unset: mixture.MIX of the scene)", PLUS, lo=0, hi=1),
    Option("tau", "float", None, "Boltzmann temperature of the map sampler's walks (cost units)", ("pfmap",),
           lo=0, lo_open=True),
    # the matching baselines
    Option("delta", "float", 2.0, "range-search half-width in Res units (inf: brute force)", SIM, lo=0,
           lo_open=True, allow_inf=True),
    Option("n_reps", "int", DEFAULT_REPS, "representatives of the fast matcher (the paper's m)", SIM, lo=1, hi=4096),
    Option("k", "int", 3, "Sim-k candidates", ("simk",), lo=1, hi=100),
    Option("weights", "choice", "inverse", "Sim-k weights: 1/(Res+eps), softmax(-Res/temperature) or uniform",
           ("simk",), choices=SIM_WEIGHTS),
    Option("eps", "float", 1.0, "offset of the inverse weights, in Res units", ("simk",), lo=0, lo_open=True),
    Option("temperature", "float", 2.0, "softmax temperature, in Res units", ("simk",), lo=0, lo_open=True),
)
BY_KEY = {o.key: o for o in OPTIONS}


def keys_of(method: str) -> tuple[str, ...]:
    """The keys ``method`` reads, in table order."""
    return tuple(o.key for o in OPTIONS if method in o.methods)


def _unknown(key: str) -> DataError:
    near = difflib.get_close_matches(key, list(BY_KEY), n=1)
    hint = f"; did you mean {near[0]}?" if near else ""
    return DataError(f"unknown option --set {key}{hint} (`pfmap methods --options` lists them)")


def _users(key: str) -> str:
    return ", ".join(BY_KEY[key].methods)


def resolve(method: str, pairs=()) -> dict:
    """Typed settings of ``method``: every key it reads, the defaults overridden by ``pairs``
    ((key, value), ...; later pairs win). Raises ``DataError`` for an unknown key, a bad value
    or a key ``method`` does not read."""
    out = {o.key: o.default for o in OPTIONS if method in o.methods}
    for key, value in pairs:
        if key not in BY_KEY:
            raise _unknown(key)
        if key not in out:
            uses = f"; it is read by {_users(key)}" if BY_KEY[key].methods else ""
            raise DataError(f"option --set {key} is not used by {method}{uses}")
        out[key] = BY_KEY[key].parse(value)
    return out


def split(methods, pairs=()) -> dict:
    """Each method's own pairs: {method: ((key, value), ...)} for ``methods`` evaluated together.

    Every pair is checked (key known, value valid); a key that none of ``methods`` reads is an
    error, a key that some read goes to those only.
    """
    methods = list(methods)
    for key, value in pairs:
        if key not in BY_KEY:
            raise _unknown(key)
        BY_KEY[key].parse(value)
        if not any(m in BY_KEY[key].methods for m in methods):
            raise DataError(f"option --set {key} is used by none of the chosen methods ({', '.join(methods)}); "
                            f"it is read by {_users(key)}")
    return {m: tuple((k, v) for k, v in pairs if m in BY_KEY[k].methods) for m in methods}


def describe(defaults_of: dict | None = None, unset: dict | None = None) -> str:
    """The table as text, one option a line (``pfmap methods --options``). ``defaults_of``:
    {method: {key: value}} per-method defaults shown beside the table's (``pfmap_plus``);
    ``unset``: {key: text} what a key without a default takes (a per-scene table), said in
    place of "unset"."""
    lines = []
    for o in OPTIONS:
        default = _show(o.default) if o.default is not None or o.key not in (unset or {}) else unset[o.key]
        for m, d in (defaults_of or {}).items():
            if o.key in d and m in o.methods:
                default += f" ({m}: {d[o.key]})"
        lines.append(f"{o.key:22s} {o.allowed()}")
        lines.append(f"{'':22s} default {default}; {o.help}; methods: {', '.join(o.methods)}")
    return "\n".join(lines)


def _show(v) -> str:
    if v is None:
        return "unset"
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, frozenset):
        return ",".join(sorted(v)) or "(none)"
    return f"{v:g}" if isinstance(v, float) else str(v)
