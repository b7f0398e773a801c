"""Warm start: compiled code kept in a user cache folder across processes, enabled by ``pfmap``.

Where: ``$PFMAP_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/pfmap_jax``, else
``~/.cache/pfmap_jax``. Two caches live there, both off with ``pfmap --no-cache`` or
``PFMAP_NO_CACHE=1``:

* ``jax/``: JAX's persistent compilation cache. JAX keys every entry by the program, the
  compile options, the JAX version and the device, so a changed code path compiles afresh
  and never reuses a stale entry. It saves XLA's compilation, not the tracing and lowering
  that come before it.
* ``aot/``: the compiled executables of the package's kernels (``pfmap_jax.executables``), keyed by
  the package's source, the JAX build, the machine and the call's signature; a hit skips
  tracing, lowering and compilation. ``PFMAP_NO_AOT=1`` keeps ``jax/`` alone (what
  ``experiments/warm_start.py`` uses to measure what ``aot/`` saves).

Measured on this CPU backend (JAX 0.10.2): a jitted function taking 35.6 s to compile cold is
back in 2.6 s from the cache; entries are written for every compilation (thresholds 0: the
many sub-second compilations of one evaluation add up). The folder is not capped: JAX's cap
(``jax_compilation_cache_max_size``) needs the ``filelock`` package, which pfmap_jax does not
depend on; delete the folder to reclaim it. ``experiments/warm_start.py`` measures
the first and the second ``pfmap evaluate`` process (``results/bench.md``).
"""
from __future__ import annotations

import os
from pathlib import Path

import jax

from pfmap_jax import executables


def cache_dir() -> Path:
    """The user cache folder of pfmap_jax (not created here)."""
    if os.environ.get("PFMAP_CACHE_DIR"):
        return Path(os.environ["PFMAP_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "pfmap_jax"


def _set(name: str) -> bool:
    """Environment variable ``name`` set to anything but '', '0', 'false' or 'no'."""
    return os.environ.get(name, "").strip().lower() not in ("", "0", "false", "no")


def disabled_by_env() -> bool:
    """``PFMAP_NO_CACHE`` set (``_set``)."""
    return _set("PFMAP_NO_CACHE")


def enable(path: Path | None = None) -> Path | None:
    """Point JAX's persistent compilation cache at ``path`` (default ``cache_dir()/jax``) and the
    kernels' executable cache at its sibling ``aot/``; returns the first folder, or None when
    the caches are switched off by the environment or cannot be created."""
    if disabled_by_env():
        return None
    folder = Path(path) if path is not None else cache_dir() / "jax"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None  # a read-only home: run without the cache rather than fail
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    if not _set("PFMAP_NO_AOT"):
        executables.enable(folder.parent / "aot")
    return folder
