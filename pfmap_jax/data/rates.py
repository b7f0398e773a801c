"""Frame rates: the ``--fps`` and ``--frame-step`` rules and the move onto the model's 0.4 s grid.

Host-side. *fps*: samples per second (2.5, the ETH/UCY rate, by default). *frame step*: the
most common difference between consecutive frames of one agent's track (the smallest on a
tie; a file where no agent is seen twice: the smallest difference between its distinct
frames). Every difference inside a track must be a multiple of the step (else a one-line error
naming the agent and frames); a larger one is a gap that splits the track.

``to_model_rate`` returns a file already on a 0.4 s grid unchanged and resamples any other onto
``origin + k * m`` (``m = 0.4 * fps * frame_step`` file frames) by linear interpolation inside
each gap-free segment, never extrapolated. A fractional ``m = num/den`` multiplies the table's
frames by ``den``; ``RateInfo.file_frame`` maps them back to the file's numbering."""
from __future__ import annotations

import dataclasses
import math
from fractions import Fraction

import numpy as np
import pandas as pd

from pfmap_jax.errors import DataError

MODEL_DT = 0.4  # seconds per model step (2.5 Hz, ETH/UCY)
DEFAULT_FPS = 2.5  # samples per second assumed for text and CSV files


@dataclasses.dataclass(frozen=True)
class RateInfo:
    """How ``to_model_rate`` mapped a file onto the 0.4 s grid: fps, frame_step (the file's),
    model_step (file frames per step, int when whole), frame_scale (table frame = file frame *
    frame_scale), table_step, origin (file frame of the grid's start), resampled, notes."""

    fps: float
    frame_step: int
    model_step: float
    frame_scale: int
    table_step: int
    origin: int
    resampled: bool
    notes: list

    def file_frame(self, frame):
        """Table frame numbers -> the file's numbering (int64 when frame_scale is 1, else float64)."""
        frame = np.asarray(frame)
        if self.frame_scale == 1:
            return frame.astype(np.int64)
        return frame.astype(np.float64) / self.frame_scale



def check_fps(fps, option: str = "--fps") -> float:
    """A user's ``--fps`` value (or that of ``option``) as a float, or a one-line ``DataError``
    naming the option and saying what to pass."""
    bad = isinstance(fps, bool)
    try:
        val = float(fps)
    except (TypeError, ValueError):
        bad = True
    if bad or not math.isfinite(val) or val <= 0:
        raise DataError(
            f"{option} must be a positive number of samples per second (e.g. {option} 2.5 for ETH/UCY, "
            f"{option} 10 for a 10 Hz file), got {fps!r}"
        )
    return val


def check_frame_step(step) -> int:
    ok = not isinstance(step, bool) and isinstance(step, (int, np.integer, float, str))
    try:
        val = float(step)
    except (TypeError, ValueError):
        ok = False
    if not ok or not math.isfinite(val) or val < 1 or val % 1:
        raise DataError(f"--frame-step must be a positive whole number of frames, got {step!r}")
    return int(val)



def frame_step_of(path, df, line_no, override):
    """(step, message-ready facts) with the divisibility check; see the module docstring."""
    f = df["frame"].to_numpy()
    a = df["agent_id"].to_numpy()
    order = np.lexsort((f, a))
    fs, as_ = f[order], a[order]
    same = as_[1:] == as_[:-1]
    d = np.diff(fs)[same]
    notes = []
    if override is not None:
        step = override
    elif d.size:
        u, c = np.unique(d, return_counts=True)
        step = int(u[np.argmax(c)])  # the most common difference; np.unique sorts, so the smallest on a tie
    else:
        u = np.unique(f)
        step = int(np.diff(u).min()) if len(u) > 1 else 1
        notes.append(
            f"note: {path}: no agent is seen twice; the frame step is taken as {step}"
            + (" (the smallest difference between frame numbers)" if len(u) > 1 else " (one frame only)")
        )
    bad = d % step != 0
    if bad.any():
        later = order[1:][same][bad]
        earlier = order[:-1][same][bad]
        i = int(np.argmin(line_no[later]))
        r, r0 = later[i], earlier[i]
        g = int(np.gcd.reduce(d))
        how = (
            f"the frame step {step} given does not divide it; pass a step that divides every frame "
            f"difference inside a track (their greatest common divisor is {g})"
            if override is not None else
            f"not a multiple of the frame step {step} (the most common frame difference inside a track, "
            f"{int(np.sum(d == step))} of {d.size}); a row off the file's frame grid, or tracks at mixed "
            f"sampling rates: fix or drop the row, resample the file to one rate, or pass --frame-step {g} "
            f"with the --fps of that step"
        )
        raise DataError(
            f"{path}:{line_no[r]}: agent {a[r]:g} goes from frame {f[r0]} to {f[r]} ({f[r] - f[r0]} frames), {how}"
        )
    return step, notes


def median_speed(df, step, fps):
    """Median speed (m/s) over consecutive one-step pairs of the same agent, or None."""
    s = df.sort_values(["agent_id", "frame"], kind="stable")
    a, f = s["agent_id"].to_numpy(), s["frame"].to_numpy()
    xy = s[["x", "y"]].to_numpy()
    one = (a[1:] == a[:-1]) & (np.diff(f) == step)
    if not one.any():
        return None
    return float(np.median(np.linalg.norm(np.diff(xy, axis=0)[one], axis=1)) * fps)



WALKING = (0.3, 2.5)  # m/s: a plausible median walking speed of pedestrians
TYPICAL_WALK = 1.2  # m/s: the rate a warning names makes the median about this (zara01: 1.15, GC: 1.12)
COMMON_FPS = (1, 1.25, 2, 2.5, 4, 5, 6, 7.5, 10, 12, 12.5, 15, 20, 24, 25, 30, 50, 60)


def speed_note(path, speed, fps: float, frame_step: int, source: str) -> str:
    """The implied median walking speed as one stderr line: a ``note:`` when plausible
    (``WALKING``), else a ``warning:`` naming the common rate that would make it a walk."""
    how = {"argument": "--fps", "file": "the file's scene rows", "default": "the default"}[source]
    at = f"at {fps:g} samples per second ({how}; one step of {frame_step} frames = {1 / fps:.3g} s)"
    if speed is None:
        return f"note: {path}: median walking speed unknown {at}: no agent is seen at two consecutive steps"
    if WALKING[0] <= speed <= WALKING[1]:
        return f"note: {path}: median walking speed {speed:.2f} m/s {at}"
    if speed == 0:
        return (f"warning: {path}: median walking speed 0 m/s {at}: every agent stands still between "
                f"consecutive steps; check the frame and position columns")
    exact = fps * TYPICAL_WALK / speed
    near = [r for r in COMMON_FPS if WALKING[0] <= speed * r / fps <= WALKING[1]]
    rate = min(near, key=lambda r: abs(math.log(speed * r / fps / TYPICAL_WALK))) if near else float(f"{exact:.3g}")
    return (f"warning: {path}: median walking speed {speed:.2f} m/s {at} is implausible for pedestrians "
            f"({WALKING[0]:g}-{WALKING[1]:g} m/s); at --fps {rate:g} it would be {speed * rate / fps:.2f} m/s "
            f"(or are the positions not in metres?)")


def model_step(fps: float, frame_step: int, dt: float = MODEL_DT):
    """File frames per model step as an exact Fraction (and the float it approximates)."""
    exact = dt * fps * frame_step
    frac = Fraction(exact).limit_denominator(1000)
    if frac == 0:
        raise DataError(
            f"--fps {fps:g} with a frame step of {frame_step} makes 0.4 s {exact:.3g} frames of the file, "
            f"too small to resample; pass the fps of the annotations (samples per second)"
        )
    return frac, exact


def to_model_rate(tracks):
    """``(table, RateInfo)``: a ``formats.Tracks`` on the model's 0.4 s grid (module docstring)."""
    t = tracks.table
    path, fps, step = tracks.path, tracks.fps, tracks.frame_step
    ms, exact = model_step(fps, step)
    f = t["frame"].to_numpy(np.int64)
    t0 = int(f.min())
    if ms == step and not ((f - t0) % step).any():
        info = RateInfo(fps, step, int(step), 1, int(step), t0, False, [])
        return t.copy(), info
    num, den = ms.numerator, ms.denominator
    if den > 1 and np.abs(f).max() > 2**62 // den:
        raise DataError(f"{path}: frame numbers up to {np.abs(f).max()} are too large to resample at {fps:g} fps")
    a = t["agent_id"].to_numpy()
    order = np.lexsort((f, a))
    f, a = f[order], a[order]
    x, y = t["x"].to_numpy()[order], t["y"].to_numpy()[order]
    T = f * den  # source times in table units (exact integers)
    new = np.r_[True, (a[1:] != a[:-1]) | (np.diff(f) > step)]
    gaps = int(np.sum(new[1:] & (a[1:] == a[:-1])))
    seg = np.cumsum(new) - 1
    starts = np.flatnonzero(new)
    ends = np.r_[starts[1:], len(f)] - 1
    base = t0 * den
    k_lo = -((base - T[starts]) // num)  # ceil((T_start - base) / num)
    k_hi = (T[ends] - base) // num
    cnt = np.maximum(k_hi - k_lo + 1, 0)
    q_seg = np.repeat(np.arange(len(starts)), cnt)
    first = np.cumsum(cnt) - cnt
    q_k = k_lo[q_seg] + (np.arange(int(cnt.sum())) - first[q_seg])
    Q = base + q_k * num
    # one increasing key over all segments: offset of the segment + time inside it
    span = T[ends] - T[starts]
    off = np.r_[0, np.cumsum(span + 1)[:-1]]
    src_key = off[seg] + (T - T[starts][seg])
    q_key = off[q_seg] + (Q - T[starts][q_seg])
    left = np.searchsorted(src_key, q_key, side="right") - 1
    right = np.minimum(left + 1, ends[q_seg])
    dT = T[right] - T[left]
    w = np.where(dT > 0, (Q - T[left]) / np.where(dT > 0, dT, 1), 0.0)
    out = pd.DataFrame({
        "frame": Q.astype(np.int64),
        "agent_id": a[left],
        "x": x[left] + w * (x[right] - x[left]),
        "y": y[left] + w * (y[right] - y[left]),
    }).sort_values(["frame", "agent_id"], kind="stable").reset_index(drop=True)
    n_agents = len(np.unique(a))
    dropped = n_agents - len(np.unique(out["agent_id"].to_numpy()))
    m_txt = f"{num}" if den == 1 else f"{num}/{den}"
    how = ("by linear interpolation inside each agent's observed span, never extrapolated: "
           f"{len(t)} rows -> {len(out)}")
    if ms == step:
        note = (f"note: {path}: some tracks are annotated between the 0.4 s steps counted from the first "
                f"frame {t0}; all are put onto those steps {how}")
    else:
        note = (f"note: {path}: resampled from {fps:g} to {1 / MODEL_DT:g} samples per second (0.4 s = "
                f"{m_txt} frames of the file) {how}")
    if gaps:
        note += f"; {gaps} gap(s) inside tracks (frame differences above {step}) kept, never interpolated across"
    if dropped:
        note += f"; {dropped} of {n_agents} agents have no sample on the 0.4 s grid and are left out"
    if den > 1:
        note += f"; frame numbers are the file's times {den} (file frame = frame / {den})"
    if not math.isclose(float(ms), exact, rel_tol=1e-9):
        note += f"; 0.4 s taken as {m_txt} frames (asked {exact:.9g})"
    notes = [note]
    info = RateInfo(fps, step, num if den == 1 else num / den, den, num, t0, True, notes)
    return out, info

