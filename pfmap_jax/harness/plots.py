"""Figures: the map panels of the paper's figure 5, a query's samples, and a figure-10 scene view.

Host-side; matplotlib lives only here (the CLI imports it inside the drawing commands).
Over 400 lines: the three figures share one colour table and their drawing helpers.

* ``plot_sample``: one query in its agent frame, a heat map per map term, the obstacle mask
  and the final map with the path, truth, track, neighbours, candidates, destination and
  baselines (pfmap_plus: its scaled grid, goal bowl, descended path and walked trajectory).
* ``plot_samples``: one query's K sampled futures and their KDE density over its final map.
* ``plot_scene``: several methods' predictions against the truth over a scene's obstacles."""
from __future__ import annotations

import copy
import dataclasses
import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; never a window
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import colors as mcolors  # noqa: E402
from matplotlib.patches import Circle, Patch  # noqa: E402

from pfmap_jax.grid import GridConfig  # noqa: E402
from pfmap_jax.harness.distribution import kde_density  # noqa: E402
from pfmap_jax.models.common import cvm_fallback  # noqa: E402
from pfmap_jax.types import Batch, to_local, to_world  # noqa: E402

# One colour per method, shared by both figures.
METHOD_COLOURS = {
    "pfmap": "#d62728",
    "truth": "#2ca02c",
    "cvm": "#1f77b4",
    "linear": "#9467bd",
    "simk": "#ff7f0e",
    "sim1": "#8c564b",
    "pfmap_plus": "#e377c2",
}
_TERM_PANELS = (  # (MapTerms field, panel title)
    ("neighbours", r"$\varphi_{in}$: neighbours' influence"),
    ("candidates", r"$\varphi_c$: matched candidates"),
    ("speed", r"$\varphi_v$: reachable at observed speed"),
    ("min_distance", r"$\varphi_{dmin}$: preferred distance"),
    ("linearity", r"$\varphi_l$: linearity to destination"),
)


def grid_extent(grid: GridConfig) -> tuple[float, float, float, float]:
    """(left, right, bottom, top) in metres of the map drawn with x horizontal, y vertical."""
    return (grid.x_min, grid.x_min + grid.rows * grid.cell, grid.y_min, grid.y_min + grid.cols * grid.cell)


def per_sample_ade(pred, truth) -> np.ndarray:
    """Mean displacement error of each sample: pred, truth [B, p, 2] -> [B]."""
    return np.linalg.norm(np.asarray(pred) - np.asarray(truth), axis=-1).mean(axis=-1)


def sample_outputs(batch: Batch, i: int, model, predictors: dict | None = None) -> dict:
    """Everything ``plot_sample`` draws for sample ``i`` (agent frame, NumPy), the model run on that
    sample alone; world-frame baseline ``predictors`` brought to the agent frame. ``out["pfmap"]``
    is the model's trajectory, ``out["method"]`` its name."""
    one = batch.take([i])
    out = _motion_outputs(one, model) if hasattr(model, "fields_local") else _pfmap_outputs(one, model)
    for name, predictor in (predictors or {}).items():
        world = np.asarray(predictor(one), np.float64)
        out["baselines"][name] = to_local(world, one.origin, one.rotation)[0]
    return out


def _pfmap_outputs(one: Batch, model) -> dict:
    single = _single_chunk(model)
    traj, pred, fm, cand, cand_mask = single.maps_local(one)
    out = {
        "batch": one,
        "grid": model.cfg.map.grid,
        "pfmap": np.asarray(traj[0], np.float64),
        "dest": np.asarray(pred.dest[0]),
        "reached": bool(pred.reached[0]),
        **_map_fields(fm),
        "cand": np.asarray(cand[0]),
        "cand_mask": np.asarray(cand_mask[0]),
        "baselines": {},
        "method": "pfmap",
    }
    return out


def _map_fields(fm) -> dict:
    """The first query's map of a batched ``FeatureMap`` (both models' plots draw these)."""
    return {"weights": np.asarray(fm.weights[0]), "passable": np.asarray(fm.passable[0]),
            "target_ij": np.asarray(fm.target_ij[0]),
            "terms": {name: np.asarray(getattr(fm.terms, name)[0]) for name in fm.terms._fields}}


def scaled_grid(grid: GridConfig, scale: float) -> GridConfig:
    """``grid`` with metres per cell times ``scale`` (pfmap_plus's per-agent grid), same cells."""
    cell = grid.cell * scale  # lengths set so that rows/cols round to the same counts
    return GridConfig(length=grid.rows * cell, width=(grid.cols - 0.5) * cell, cell=cell, x_min=grid.x_min * scale)


def _motion_outputs(one: Batch, model) -> dict:
    """``sample_outputs`` of a ``MotionModel`` (pfmap_plus): its map on the scaled grid, the
    goal bowl, the descended path (``verts``) and the trajectory walked along it."""
    pred, field, verts = (jax_tree_numpy(x) for x in model.fields_local(one))
    traj, _ = cvm_fallback(one.obs, np.asarray(pred.traj, np.float64))  # as ``forecast_local``
    fm = field.fmap
    verts = np.asarray(verts[0], np.float64)
    keep = np.concatenate([[True], np.any(np.diff(verts, axis=0) != 0, axis=1)])  # padded tail repeats the end
    return {
        "batch": one,
        "grid": scaled_grid(model.cfg.map.grid, float(pred.scale[0])),
        "scale": float(pred.scale[0]),
        "pfmap": traj[0],
        "dest": np.asarray(field.dest[0]),
        "reached": bool(pred.reached[0]),
        **_map_fields(fm),
        "goal": np.asarray(field.terminal[0]),
        "path": verts[keep],
        "cand": np.zeros((0,) + traj.shape[1:]),
        "cand_mask": np.zeros(0, bool),
        "baselines": {},
        "method": "pfmap_plus",
    }


def jax_tree_numpy(x):
    """A NamedTuple (or array) of device arrays as NumPy, field by field."""
    if hasattr(x, "_fields"):
        return type(x)(*(jax_tree_numpy(v) for v in x))
    return np.asarray(x)


def _single_chunk(model):
    """A shallow copy of a ``PFMap`` whose jitted chunk is one query (cheap for plots)."""
    if model.cfg.chunk == 1:
        return model
    one = copy.copy(model)
    one.cfg = dataclasses.replace(model.cfg, chunk=1)
    return one


def _with_start(path) -> np.ndarray:
    """Prepend the agent's current position (the frame's origin) to a future path [p, 2]."""
    return np.concatenate([np.zeros((1, 2)), np.asarray(path)], axis=0)


def _view_limits(s: dict, grid: GridConfig):
    """Axis limits: the grid, the observed track and the futures, with a margin."""
    ext = grid_extent(grid)
    pts = [s["batch"].obs[0], s["pfmap"], s["batch"].fut[0], np.array([[ext[0], ext[2]], [ext[1], ext[3]]])]
    pts += list(s["baselines"].values())
    pts = np.concatenate([p for p in pts if len(p)])
    pts = pts[np.isfinite(pts).all(axis=1)]
    lo, hi = pts.min(axis=0) - 0.5, pts.max(axis=0) + 0.5
    # keep wild baselines from shrinking the map to nothing
    lo = np.maximum(lo, [ext[0] - 6.0, ext[2] - 4.0])
    hi = np.minimum(hi, [ext[1] + 4.0, ext[3] + 4.0])
    return (lo[0], hi[0]), (lo[1], hi[1])


def _draw_obstacles_local(ax, one: Batch, **kw):
    style = dict(color="k", lw=2.0, zorder=4)
    style.update(kw)
    for seg, ok in zip(one.seg[0], one.seg_mask[0]):
        if ok:
            ax.plot([seg[0], seg[2]], [seg[1], seg[3]], **style)
    for c, ok in zip(one.circ[0], one.circ_mask[0]):
        if ok:
            ax.add_patch(Circle((c[0], c[1]), c[2], fill=False, ec=style["color"], lw=style["lw"], zorder=4))


def _draw_context(ax, s: dict, *, neighbours=True, label=False):
    """Observed track, neighbours' tracks (last position as a dot) and the grid outline."""
    one = s["batch"]
    obs = one.obs[0][-int(one.obs_steps[0]):]
    ax.plot(obs[:, 0], obs[:, 1], "o-", color="k", ms=3, lw=1.5, zorder=6, label="observed track" if label else None)
    if neighbours:
        first = True
        for trk, m in zip(one.nbr[0], one.nbr_mask[0]):
            if not m.any():
                continue
            pts = trk[m]
            ax.plot(pts[:, 0], pts[:, 1], "-", color="0.35", lw=1.0, zorder=5,
                    label="neighbours (dot: now)" if label and first else None)
            if m[-1]:
                ax.plot(trk[-1, 0], trk[-1, 1], "o", color="0.35", ms=5, mec="w", zorder=5)
            first = False
    ext = grid_extent(s["grid"])
    ax.add_patch(plt.Rectangle((ext[0], ext[2]), ext[1] - ext[0], ext[3] - ext[2], fill=False,
                               ec="0.5", lw=0.8, ls=":", zorder=3))


def _heat(ax, fig, values, grid, *, cmap, norm, label, extend="neither"):
    im = ax.imshow(values.T, origin="lower", extent=grid_extent(grid), cmap=cmap, norm=norm,
                   interpolation="nearest", aspect="equal", zorder=1, gid="heat")
    # an inset in axes coordinates follows the aspect-shrunk box (a gridspec colourbar
    # would sit at the far edge of the cell)
    cax = ax.inset_axes([1.015, 0.0, 0.025, 1.0])
    # "%.2g" ticks: no offset text (1e-7) floating over the panel title
    cb = fig.colorbar(im, cax=cax, extend=extend, format=None if isinstance(norm, mcolors.SymLogNorm) else "%.2g")
    cb.set_label(label, fontsize=8)
    cb.ax.tick_params(labelsize=7)
    return im


def _term_norm(values):
    """Symmetric colour scale around 0 (terms are signed); a unit scale when all zero."""
    m = float(np.abs(values).max())
    m = m if m > 0 else 1.0
    return mcolors.Normalize(-m, m)


def _impassable_overlay(ax, passable, grid, *, label=False):
    mask = np.ma.masked_where(passable.T, np.ones_like(passable.T, float))
    ax.imshow(mask, origin="lower", extent=grid_extent(grid), cmap=mcolors.ListedColormap(["0.25"]),
              interpolation="nearest", aspect="equal", zorder=2, alpha=0.85)
    if label:
        return Patch(color="0.25", alpha=0.85, label=r"impassable ($\varphi_o=-\infty$)")
    return None


def plot_sample(batch: Batch, i: int, model, predictors: dict | None, out_png, *, title: str = "", dpi: int = 110,
                close: bool = True):
    """Figure 5 for sample ``i``: one panel per map term and the final map.

    Args: model a ``PFMap`` or pfmap_plus's model; predictors name -> world-frame predictor drawn
    on the final panel. Writes ``out_png``; returns ``sample_outputs`` plus ``size_px`` (height,
    width), or ``(data, figure)`` with ``close=False``."""
    s = sample_outputs(batch, i, model, predictors)
    grid = s["grid"]
    one = s["batch"]
    xlim, ylim = _view_limits(s, grid)
    span = (xlim[1] - xlim[0]) / max(ylim[1] - ylim[0], 1e-6)

    panel_h = 5.4 / span + 0.9  # inches of one small panel (about 5.4 in of data wide) incl. labels
    final_h = 12.0 / span + 0.9
    fig = plt.figure(figsize=(19.5, 2 * panel_h + final_h + 0.8), constrained_layout=True)
    gs = fig.add_gridspec(3, 3, height_ratios=[panel_h, panel_h, final_h])
    panels = [fig.add_subplot(gs[r, c]) for r in range(2) for c in range(3)]
    final = fig.add_subplot(gs[2, :2])
    legend_ax = fig.add_subplot(gs[2, 2])
    legend_ax.axis("off")

    # (a) obstacles: the passable mask and the raw obstacles
    ax = panels[0]
    _heat(ax, fig, s["passable"].astype(float), grid, cmap=mcolors.ListedColormap(["0.25", "#f2f2e6"]),
          norm=mcolors.Normalize(0, 1), label="passable (1) / obstacle (0)")
    _draw_obstacles_local(ax, one, color="#8b0000")
    _draw_context(ax, s)
    ax.set_title(r"(a) $\varphi_o$: obstacles ($-\infty$ cells dark)", fontsize=10)

    for ax, (name, ttl), letter in zip(panels[1:], _TERM_PANELS, "bcdef"):
        vals = s["terms"][name]
        if name == "candidates" and "goal" in s and not np.any(vals):
            _goal_panel(ax, fig, s, letter)
            continue
        _heat(ax, fig, vals, grid, cmap="RdBu_r", norm=_term_norm(vals), label="weight change")
        _draw_context(ax, s, neighbours=name in ("neighbours", "min_distance"))
        if name == "candidates":
            _draw_candidates(ax, s)
        if name in ("candidates", "linearity"):
            ax.plot(*s["dest"], "*", color="gold", mec="k", ms=13, zorder=8)
        if name == "linearity":
            ax.plot([0, s["dest"][0]], [0, s["dest"][1]], "--", color="k", lw=1, zorder=7)
        note = "" if np.any(vals) else "  [all zero]"
        ax.set_title(f"({letter}) {ttl}{note}", fontsize=10)

    _final_panel(final, legend_ax, fig, s)
    for ax in panels + [final]:
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=7)
        ax.grid(False)
    for ax in panels:
        ax.set_xlabel("x along heading [m]", fontsize=8)
        ax.set_ylabel("y (left) [m]", fontsize=8)
    final.set_xlabel("x along the observed heading [m]")
    final.set_ylabel("y, to the agent's left [m]")

    head = (f"{one.scene[0]}  sample {i}  agent {_fmt_id(one.agent_id[0])}  frame {int(one.start_frame[0])}  "
            f"p={len(s['pfmap'])}  model {s['method']}")
    fig.suptitle(head + (f"\n{title}" if title else ""), fontsize=12)
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=dpi)
    w_in, h_in = fig.get_size_inches()
    s["size_px"] = (int(round(h_in * dpi)), int(round(w_in * dpi)))
    if not close:
        return s, fig
    plt.close(fig)
    return s


def _final_panel(ax, legend_ax, fig, s: dict):
    """Panel (g): the final weights with the obstacles, context, candidates, truth, baselines
    and the model's path and destination; its legend on ``legend_ax``."""
    grid, one = s["grid"], s["batch"]
    # a few candidate cells dwarf the rest (hundreds against w0 ~ 10): a symmetric-log
    # scale keeps the small terms visible without clipping the large ones
    w = s["weights"]
    vals = w[s["passable"]] if s["passable"].any() else w.ravel()
    lo, hi = float(vals.min()), float(vals.max())
    hi = hi if hi > lo else lo + 1.0
    _heat(ax, fig, w, grid, cmap="viridis", norm=mcolors.SymLogNorm(linthresh=1.0, vmin=lo, vmax=hi, base=10),
          label=r"final weight $w_{ij}$ (eq. 13, symlog scale)")
    handles = [_impassable_overlay(ax, s["passable"], grid, label=True)]
    _draw_obstacles_local(ax, one, color="#8b0000")
    _draw_context(ax, s, label=True)
    _draw_candidates(ax, s, label=True)
    ti, tj = s["target_ij"]
    ax.add_patch(plt.Rectangle((grid.x_min + ti * grid.cell, grid.y_min + tj * grid.cell), grid.cell, grid.cell,
                               fill=False, ec="gold", lw=2, zorder=7))
    truth = _with_start(one.fut[0])
    ax.plot(truth[:, 0], truth[:, 1], "o-", color=METHOD_COLOURS["truth"], ms=4, lw=2.5, zorder=9.5,
            label="ground truth")
    for name, path in s["baselines"].items():
        p = _with_start(path)
        ax.plot(p[:, 0], p[:, 1], "s--", color=METHOD_COLOURS.get(name), ms=3, lw=1.6, zorder=9,
                label=f"{name} (ADE {per_sample_ade(path, one.fut[0]):.2f} m)")
    method = s["method"]
    if "path" in s:  # pfmap_plus: the descended map path, then the trajectory walked along it
        ax.plot(s["path"][:, 0], s["path"][:, 1], ":", color=METHOD_COLOURS[method], lw=1.8, zorder=9.8,
                label=f"{method} map path (descended, shortcut)", gid=f"{method}_map_path")
        what, star = "walked at its speed profile", "goal centre D (speed model)"
    else:
        what, star = "shortest path", "predicted destination"
    path = _with_start(s["pfmap"])
    ax.plot(path[:, 0], path[:, 1], "D-", color=METHOD_COLOURS[method], ms=4, lw=2.5, zorder=10,
            label=f"{method} {what} (ADE {per_sample_ade(s['pfmap'], one.fut[0]):.2f} m)", gid=f"{method}_path")
    ax.plot(*s["dest"], "*", color="gold", mec="k", ms=16, zorder=11,
            label=star + ("" if s["reached"] else " (not reached)"))
    leg_h, leg_l = ax.get_legend_handles_labels()
    leg_h += [h for h in handles if h is not None]
    leg_l += [h.get_label() for h in handles if h is not None]
    legend_ax.legend(leg_h, leg_l, loc="center left", fontsize=10, frameon=True)
    scaled = f", {s['scale']:.2f} x metres per cell" if s.get("scale", 1.0) > 1.0 else ""
    ax.set_title(f"(g) final map and predictions (dotted box: map extent{scaled}; gold box: destination cell)",
                 fontsize=11)


def _goal_panel(ax, fig, s: dict, letter: str):
    """pfmap_plus's goal bowl (the terminal cost of stopping in a cell; +inf: impassable)."""
    goal = s["goal"]
    fin = goal[np.isfinite(goal)]
    hi = float(fin.max()) if fin.size and fin.max() > 0 else 1.0
    im = _heat(ax, fig, np.ma.masked_invalid(goal), s["grid"], cmap="viridis_r", norm=mcolors.Normalize(0.0, hi),
               label="cost of stopping (path-cost units)")
    im.set_gid("goal")
    _draw_context(ax, s, neighbours=False)
    ax.plot(*s["dest"], "*", color="gold", mec="k", ms=13, zorder=8)
    ax.set_title(rf"({letter}) goal region $w_{{goal}}|c-D|^2/2\sigma^2$ ($\varphi_c$ off)", fontsize=10)


def _draw_candidates(ax, s: dict, *, label=False):
    first = True
    for c, ok in zip(s["cand"], s["cand_mask"]):
        if not ok:
            continue
        p = _with_start(c)
        ax.plot(p[:, 0], p[:, 1], "-", color="#ff9896", lw=1.2, alpha=0.95, zorder=6,
                label="matched candidates' futures" if label and first else None)
        first = False


def _fmt_id(a) -> str:
    try:
        f = float(a)
        return str(int(f)) if f.is_integer() else f"{f:g}"
    except (TypeError, ValueError):
        return str(a)


def plot_samples(batch: Batch, i: int, model, samples, method: str, out_png, *, dpi: int = 110,
                 close: bool = True):
    """The K sampled futures of sample ``i`` over its final map (``pfmap show --samples K``).

    samples [K, p, 2] in the agent frame, drawn with their density (``distribution.kde_density``),
    the truth and pfmap's prediction. Returns ``sample_outputs`` plus ``samples``, ``density``
    [X, Y] on ``mesh`` (xs, ys), or ``(data, figure)`` with ``close=False``."""
    s = sample_outputs(batch, i, model)
    samples = np.asarray(samples, np.float64)
    grid, one = s["grid"], s["batch"]
    s["baselines"] = {"samples": samples.reshape(-1, 2)}  # the view covers them (``_view_limits``)
    xlim, ylim = _view_limits(s, grid)
    xs, ys = np.linspace(*xlim, 140), np.linspace(*ylim, 100)
    mesh = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
    dens = np.asarray(kde_density(samples, mesh)).reshape(len(xs), len(ys))
    s.update(samples=samples, density=dens, mesh=(xs, ys))

    span = (xlim[1] - xlim[0]) / max(ylim[1] - ylim[0], 1e-6)
    fig, ax = plt.subplots(figsize=(12.0, 12.0 / span + 1.4), constrained_layout=True)
    ax.imshow(s["weights"].T, origin="lower", extent=grid_extent(grid), cmap="Greys", interpolation="nearest",
              aspect="equal", zorder=1, alpha=0.45, norm=mcolors.SymLogNorm(linthresh=1.0))
    _impassable_overlay(ax, s["passable"], grid)
    masked = np.ma.masked_less(dens.T, dens.max() * 1e-3 if dens.max() > 0 else np.inf)
    im = ax.imshow(masked, origin="lower", extent=(xs[0], xs[-1], ys[0], ys[-1]), cmap="magma_r", alpha=0.75,
                   interpolation="bilinear", aspect="equal", zorder=2, gid="density")
    fig.colorbar(im, ax=ax, shrink=0.8, label="sample density, mean over steps [1/m$^2$]")
    _draw_obstacles_local(ax, one, color="#8b0000")
    _draw_context(ax, s)
    for j, smp in enumerate(samples):
        p = _with_start(smp)
        ax.plot(p[:, 0], p[:, 1], "-", color="#1f77b4", lw=0.9, alpha=0.7, zorder=7, gid=f"sample{j}",
                label=f"{len(samples)} samples of {method}" if j == 0 else None)
    truth = _with_start(one.fut[0])
    ax.plot(truth[:, 0], truth[:, 1], "o-", color=METHOD_COLOURS["truth"], ms=4, lw=2.5, zorder=9,
            label="ground truth")
    path = _with_start(s["pfmap"])
    ax.plot(path[:, 0], path[:, 1], "D-", color=METHOD_COLOURS["pfmap"], ms=4, lw=2.0, zorder=8,
            label="pfmap prediction")
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_xlabel("x along the observed heading [m]")
    ax.set_ylabel("y, to the agent's left [m]")
    ax.legend(loc="best", fontsize=9)
    ax.set_title(f"{one.scene[0]}  sample {i}  agent {_fmt_id(one.agent_id[0])}  frame {int(one.start_frame[0])}  "
                 f"p={samples.shape[1]}: {method}'s samples and their density over pfmap's final map", fontsize=10)
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=dpi)
    if not close:
        return s, fig
    plt.close(fig)
    return s


def spread_samples(batch: Batch, n: int = 15, *, min_travel: float = 1.0) -> np.ndarray:
    """Indices of ``n`` moving samples (future travel >= ``min_travel``) spread over the sequence by
    (file, start frame), one per agent."""
    travel = np.linalg.norm(batch.fut[:, -1] - np.zeros(2), axis=-1)
    ok = np.flatnonzero(travel >= min_travel)
    if len(ok) == 0:
        ok = np.arange(batch.size)
    order = ok[np.lexsort((batch.start_frame[ok], batch.scene[ok].astype(str)))]
    chosen, agents = [], set()
    for q in np.linspace(0, len(order) - 1, n):
        for step in range(len(order)):  # the nearest unused agent at or after the slot
            j = order[min(len(order) - 1, int(round(q)) + step)]
            key = (str(batch.scene[j]), float(batch.agent_id[j]))
            if key not in agents:
                agents.add(key)
                chosen.append(j)
                break
    return np.unique(np.asarray(chosen, int))


def plot_scene(scene: str, batch: Batch, predictions: dict, out_png, *, idx=None, n: int = 15,
               obstacles=None, background=None, title: str = "", dpi: int = 110):
    """Figure 10: methods' predictions vs the truth for a selection of one scene's samples.

    Args: predictions name -> world [B, p, 2] (NaN rows: not computed); idx the samples drawn
    (default ``spread_samples``); obstacles (segments [S, 4], circles [C, 3]); background world
    tracks drawn faintly. Returns the indices drawn."""
    idx = spread_samples(batch, n) if idx is None else np.asarray(idx, int)
    obs_w = to_world(batch.obs[idx], batch.origin[idx], batch.rotation[idx])
    fut_w = to_world(batch.fut[idx], batch.origin[idx], batch.rotation[idx])
    pts = np.concatenate([obs_w.reshape(-1, 2), fut_w.reshape(-1, 2)]
                         + [np.asarray(p)[idx].reshape(-1, 2) for p in predictions.values()])
    pts = pts[np.isfinite(pts).all(axis=1)]
    lo, hi = pts.min(axis=0) - 1.0, pts.max(axis=0) + 1.0
    aspect = (hi[0] - lo[0]) / (hi[1] - lo[1])  # size the figure to the data (hotel is tall)
    fig, ax = plt.subplots(figsize=(float(np.clip(9.0 * aspect, 6.0, 16.0)) + 4.0, 9.0), constrained_layout=True)
    for trk in background or []:
        ax.plot(trk[:, 0], trk[:, 1], "-", color="0.85", lw=0.5, zorder=0)
    if obstacles is not None:
        segs, circs = obstacles
        for k, sg in enumerate(segs):
            ax.plot([sg[0], sg[2]], [sg[1], sg[3]], "-", color="#8b0000", lw=2, zorder=1,
                    label="obstacles" if k == 0 else None)
        for c in circs:
            ax.add_patch(Circle((c[0], c[1]), c[2], fill=False, ec="#8b0000", lw=2, zorder=1))
    ades = {name: [] for name in predictions}
    for r, j in enumerate(idx):
        start = batch.origin[j][None]
        steps = int(batch.obs_steps[j])
        ax.plot(obs_w[r, -steps:, 0], obs_w[r, -steps:, 1], ".-", color="k", lw=1.2, ms=3, zorder=3,
                label="observed" if r == 0 else None)
        t = np.concatenate([start, fut_w[r]])
        ax.plot(t[:, 0], t[:, 1], "-", color=METHOD_COLOURS["truth"], lw=2.4, zorder=4,
                label="ground truth" if r == 0 else None)
        ax.annotate(str(j), obs_w[r, -steps], fontsize=8, color="0.2", zorder=6,
                    bbox=dict(boxstyle="round,pad=0.1", fc="w", ec="none", alpha=0.7))
        ax.plot(*fut_w[r, -1], "o", color=METHOD_COLOURS["truth"], ms=4, zorder=4)
        for name, pred in predictions.items():
            pw = np.asarray(pred[j])
            if not np.isfinite(pw).all():
                continue
            ades[name].append(float(per_sample_ade(pw, fut_w[r])))
            p = np.concatenate([start, pw])
            solid = name.startswith("pfmap")  # the map models solid, the baselines dashed
            ax.plot(p[:, 0], p[:, 1], "-" if solid else "--", color=METHOD_COLOURS.get(name),
                    lw=2.0 if solid else 1.4, zorder=5 if solid else 4, label=name if r == 0 else None)
            ax.plot(*pw[-1], "o" if solid else "x", color=METHOD_COLOURS.get(name), ms=4, zorder=5)
    handles, labels = ax.get_legend_handles_labels()  # method labels get their mean ADE here
    labels = [f"{lb} (mean ADE of these {np.mean(ades[lb]):.2f} m)" if ades.get(lb) else lb for lb in labels]
    ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("world x [m]")
    ax.set_ylabel("world y [m]")
    head = (f"{scene}: {len(idx)} test samples (number: sample index at the track's start; "
            f"markers: final points), p={batch.fut.shape[1]}")
    width = int(fig.get_size_inches()[0] * 8)  # characters that fit: a narrow scene wraps its title
    ax.set_title("\n".join(textwrap.fill(ln, width) for ln in [head] + ([title] if title else [])))
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=dpi)
    plt.close(fig)
    return idx
