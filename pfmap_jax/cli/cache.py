"""Warm start: compiled code kept in a user cache folder across processes, enabled by ``pfmap``.

The folder is ``$PFMAP_CACHE_DIR``, else ``$XDG_CACHE_HOME/pfmap_jax``, else
``~/.cache/pfmap_jax``; ``pfmap --no-cache`` or ``PFMAP_NO_CACHE=1`` turns both caches off:
``jax/``, JAX's persistent compilation cache (XLA's compile step), and ``aot/``, the package's
compiled executables (``pfmap_jax.executables``: tracing and lowering too; ``PFMAP_NO_AOT=1``
keeps ``jax/`` alone). The folder is not capped (JAX's cap needs ``filelock``); delete it to
reclaim the space. Measured by ``experiments/warm_start.py`` (``results/bench.md``)."""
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
