"""Gauss-Seidel "fast sweeping" for the single-target shortest-path distances.

Same model and same fixed point as ``relax.distance_to_target`` (stepping from cell
``a`` into its 8-neighbour ``b`` costs ``|a - b|`` metres times ``cost[b]``; ``+inf`` cells
cannot be entered), but information travels across the whole grid in one pass instead of
one cell per Jacobi sweep:

* a *round* is a downward pass over the rows (``lax.scan``, top -> bottom) followed by an
  upward pass (bottom -> top);
* in a pass, row ``i`` first takes the three neighbours of the *already updated* previous
  row (``min(d, |step| * cost[b] + d[b])``), then propagates along the row left -> right and
  right -> left. The 1-D part ``d[j] = min(d[j], d[j-1] + s * cost[j-1])`` is a min-plus
  prefix scan, done by recursive doubling (``ceil(log2 W)`` shifted ``min``/``+`` steps);
* rounds repeat under ``lax.while_loop`` until a round changes no value (bounded by
  ``H * W`` rounds). Every update is ``min(old, candidate)``, so values only fall and the
  loop terminates; with all costs ``> 0`` the fixed point is the exact shortest distance
  (up to float rounding of path sums, which are added in a different order than a
  sequential walk: relative differences are ~1e-7).

Written for ONE grid (``[H, W]``); it is jittable and vmappable as is. ``rounds`` counts
rounds including the final one that changed nothing.
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax import lax

from pfmap_jax.path.cost import step_lengths
from pfmap_jax.path.relax import with_batch_rule


def _shift(x, s: int, axis: int, fill):
    """``out[..., j] = x[..., j - s]`` along ``axis`` (``s`` may be negative), ``fill`` outside."""
    n = x.shape[axis]
    pad = [(0, 0)] * x.ndim
    if s >= 0:
        pad[axis] = (s, 0)
        start = 0
    else:
        pad[axis] = (0, -s)
        start = -s
    padded = jnp.pad(x, pad, constant_values=fill)
    return lax.slice_in_dim(padded, start, start + n, axis=axis)


def _min(a, b):
    # costs are >= 0 or +inf, so no NaN can arise: where(a < b) is the min and vectorises.
    return jnp.where(a < b, a, b)


def _doubling_steps(a, direction: int, axis: int):
    """The step sums of the min-plus doubling scan (depend on the costs only).

    ``a[k]`` is the cost of stepping *into* cell ``k`` along the row. Returns ``[(s, w_s)]``
    for ``s = 1, 2, 4, ...`` where ``w_s[j]`` is the cost of the ``s`` steps ending at ``j``
    in ``direction`` (``+inf`` where they would leave the row).
    """
    n = a.shape[axis]
    w = _shift(a, direction, axis, jnp.inf)  # w[j] = cost of the step (j - dir) -> j
    out, s = [], 1
    while s < n:
        out.append((s, w))
        if 2 * s < n:
            w = w + _shift(w, direction * s, axis, jnp.inf)
        s *= 2
    return out


def _minplus_scan(d, steps, direction: int, axis: int):
    """In-row propagation ``d[j] = min(d[j], d[j - direction] + a[j - direction])``, closed.

    Recursive doubling: after level ``s`` every ``d[j]`` holds ``min_k d[k] + sum(steps
    k -> j)`` over the last ``2 s`` cells (``steps`` from ``_doubling_steps``).
    """
    for s, w in steps:
        d = _min(d, _shift(d, direction * s, axis, jnp.inf) + w)
    return d


def _row_update(prev, prev_s, prev_d, row, lr, rl):
    """Row update from the updated previous row (its three neighbours), then along the row.

    All [W] (or [W, b]: a trailing batch axis rides along): prev/row distances, prev_s/prev_d
    straight/diagonal step costs into the previous row's cells; lr/rl this row's doubling
    step sums (left -> right, right -> left).
    """
    straight = prev_s + prev
    diag = prev_d + prev
    new = _min(row, straight)
    new = _min(new, _shift(diag, 1, 0, jnp.inf))  # b = (i-1, j-1)
    new = _min(new, _shift(diag, -1, 0, jnp.inf))  # b = (i-1, j+1)
    new = _minplus_scan(new, lr, 1, 0)  # left -> right
    new = _minplus_scan(new, rl, -1, 0)  # right -> left
    return new


def _row_steps(step_s):
    """Doubling step sums of every row: step_s [H, W, ...] -> (lr, rl) lists of (s, [H, W, ...])."""
    return _doubling_steps(step_s, 1, 1), _doubling_steps(step_s, -1, 1)


def _pass(dist, step_s, step_d, steps, reverse: bool):
    """One directional pass over the rows. dist, step_s, step_d [H, W, ...] -> same."""
    inf_row = jnp.full(dist.shape[1:], jnp.inf, dist.dtype)
    lr, rl = steps
    lr_w = [w for _, w in lr]
    rl_w = [w for _, w in rl]

    def body(carry, xs):
        prev, prev_s, prev_d = carry
        row, row_s, row_d, lr_r, rl_r = xs
        new = _row_update(prev, prev_s, prev_d, row,
                          [(s, w) for (s, _), w in zip(lr, lr_r)], [(s, w) for (s, _), w in zip(rl, rl_r)])
        return (new, row_s, row_d), new

    _, out = lax.scan(body, (inf_row, inf_row, inf_row), (dist, step_s, step_d, lr_w, rl_w), reverse=reverse)
    return out


def sweep_round(dist, step_s, step_d, steps):
    """One round: downward pass then upward pass. -> [H, W, ...]."""
    dist = _pass(dist, step_s, step_d, steps, reverse=False)
    return _pass(dist, step_s, step_d, steps, reverse=True)


def _init(cost, target_ij, cell: float):
    """Step costs and initial distances. cost [H, W, *b], target_ij [*b, 2]."""
    h, w = cost.shape[:2]
    lengths = step_lengths(cell)
    step_s = lengths[1] * cost  # (-1, 0): straight step into each cell
    step_d = lengths[0] * cost  # (-1, -1): diagonal step into each cell
    extra = (1,) * (cost.ndim - 2)
    i = jnp.arange(h).reshape((h, 1) + extra)
    j = jnp.arange(w).reshape((1, w) + extra)
    is_t = (i == target_ij[..., 0]) & (j == target_ij[..., 1])
    dist0 = jnp.where(is_t, 0.0, jnp.inf).astype(cost.dtype)
    return dist0, step_s, step_d, _row_steps(step_s)


def _sweeping_one(cost, target_ij, cell: float):
    """The single-grid loop (the definition). cost [H, W] -> (dist [H, W], rounds [])."""
    h, w = cost.shape
    dist0, step_s, step_d, steps = _init(cost, target_ij, cell)

    def cond(c):
        _, changed, it = c
        return changed & (it < h * w)

    def body(c):
        d, _, it = c
        new = sweep_round(d, step_s, step_d, steps)
        return new, jnp.any(new != d), it + 1

    d, _, it = lax.while_loop(cond, body, (dist0, jnp.array(True), jnp.array(0, jnp.int32)))
    return d, it


# ---------------------------------------------------------------- batched rule
#
# Plain vmap of the loop above lays the batch out as [B, H, W] with W = 18 minor, which
# vectorises badly (every shift along W is a ragged minor-axis copy). The rule below runs
# the same rounds on sub-blocks laid out [H, W, b] (batch minor: row shifts are whole-vector
# offsets and the arithmetic vectorises over b). Each sub-block loops until all of its
# grids converged; a converged grid is a fixed point of a round, so the extra rounds
# change nothing, and its round count stops where the single-grid loop would stop.

SUB_BLOCK = 256


def _sweeping_block(cost, target_ij, cell: float):
    """cost [H, W, b], target_ij [b, 2] -> (dist [H, W, b], rounds [b])."""
    h, w, b = cost.shape
    dist0, step_s, step_d, steps = _init(cost, target_ij, cell)

    def cond(c):
        _, active, it = c
        return jnp.any(active & (it < h * w))

    def body(c):
        d, active, it = c
        new = sweep_round(d, step_s, step_d, steps)
        changed = jnp.any(new != d, axis=(0, 1))
        return new, active & changed, it + active.astype(jnp.int32)

    d, _, it = lax.while_loop(cond, body, (dist0, jnp.ones(b, bool), jnp.zeros(b, jnp.int32)))
    return d, it


def _sweeping_batched(cost, target_ij, cell: float, sub_block: int):
    """cost [B, H, W], target_ij [B, 2] -> (dist [B, H, W], rounds [B])."""
    B, h, w = cost.shape
    sb = min(sub_block, B)
    n = -(-B // sb)
    pad = n * sb - B
    if pad:
        cost = jnp.concatenate([cost, jnp.broadcast_to(cost[-1:], (pad, h, w))])
        target_ij = jnp.concatenate([target_ij, jnp.broadcast_to(target_ij[-1:], (pad, 2))])
    c = cost.reshape(n, sb, h, w).transpose(0, 2, 3, 1)  # [n, H, W, sb]
    t = target_ij.reshape(n, sb, 2)
    d, it = lax.map(lambda a: _sweeping_block(a[0], a[1], cell), (c, t))
    d = d.transpose(0, 3, 1, 2).reshape(n * sb, h, w)[:B]
    return d, it.reshape(n * sb)[:B]


@functools.lru_cache(maxsize=None)
def _sweeper(cell: float, sub_block: int):
    return with_batch_rule(
        lambda c, t: _sweeping_one(c, t, cell), lambda c, t: _sweeping_batched(c, t, cell, sub_block)
    )


@functools.partial(jax.jit, static_argnames=("cell", "sub_block"))
def sweeping_distance_to_target(cost, target_ij, *, cell: float = 0.2, sub_block: int = SUB_BLOCK):
    """Cost-to-go to ``target_ij`` from every cell by Gauss-Seidel fast sweeping.

    cost [H, W] entering cost per metre (``>= 0``; ``+inf`` impassable), target_ij [2] int.
    Returns (dist [H, W], rounds [] int32): ``dist = +inf`` where the target cannot be
    reached, ``dist[target] = 0``. Same distances as ``distance_to_target`` up to float
    rounding of path sums (relative ~1e-7). Under ``jax.vmap`` a batch rule runs the same
    rounds on batch-minor sub-blocks of ``sub_block`` grids (same distances and rounds).
    """
    cost = jnp.asarray(cost)
    return _sweeper(float(cell), int(sub_block))(cost, jnp.asarray(target_ij, jnp.int32))
