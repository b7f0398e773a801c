"""Compiled executables kept on disk across processes (warm start of the CLI).

JAX's persistent cache (``cli.cache``) saves XLA's compile step, but a new process still
traces and lowers every function (half of a second ``pfmap evaluate``'s extra time,
``experiments/warm_start.py``). ``cached_jit`` is ``jax.jit`` that, once ``enable(folder)`` is
called, keeps each signature's executable in ``folder`` (``serialize_executable``).

An entry's key hashes the function, the package's source, the JAX/jaxlib versions, backend,
devices, x64 flag, ``XLA_FLAGS``, the machine's CPU flags, the static arguments' ``repr`` and
the array arguments' structure, shapes and dtypes. Plain ``jax.jit`` is used while disabled
(the default), under a trace, off the default device and for an unstable static ``repr``. An
unreadable entry is recompiled; an unwritable folder is read-only. Entries are pickles: point
the folder only at a cache of your own."""
from __future__ import annotations

import dataclasses
import functools
import hashlib
import inspect
import os
import pickle
import platform
import tempfile
import threading
from pathlib import Path

import jax
from jax import api_util
from jax.experimental import serialize_executable

_STATE: dict = {"dir": None}
_LOCKS: dict = {}
_GUARD = threading.Lock()
_PACKAGE = Path(__file__).resolve().parent


def enable(folder) -> Path | None:
    """Keep executables in ``folder`` (created); returns it, or None if it cannot be created."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    _STATE["dir"] = folder
    return folder


def disable() -> None:
    """Back to plain ``jax.jit`` (executables already loaded in this process stay in use)."""
    _STATE["dir"] = None


def folder() -> Path | None:
    """The folder in use, or None while disabled."""
    return _STATE["dir"]


@functools.lru_cache(maxsize=1)
def _environment() -> str:
    """Everything outside the call that decides what XLA compiles (see the module docstring)."""
    h = hashlib.sha256()
    for f in sorted(_PACKAGE.rglob("*.py")):
        h.update(str(f.relative_to(_PACKAGE)).encode())
        h.update(f.read_bytes())
    cpu = ""
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next((line for line in fh if line.startswith(("flags", "Features"))), "")
    except OSError:
        pass
    import jaxlib

    dev = jax.devices()[0]
    parts = [h.hexdigest(), jax.__version__, jaxlib.__version__, jax.default_backend(), dev.device_kind,
             str(jax.device_count()), os.environ.get("XLA_FLAGS", ""),
             platform.machine(), hashlib.sha256(cpu.encode()).hexdigest()]
    return "\n".join(parts)


def stable_repr(x) -> str:
    """``repr`` that is the same in every process: sets and dict keys sorted (a set's own
    ``repr`` follows string hashing, which changes per process), dataclasses and named tuples
    field by field, anything else by its ``repr``."""
    if isinstance(x, (set, frozenset)):
        return f"{type(x).__name__}({{{', '.join(sorted(map(stable_repr, x)))}}})"
    if isinstance(x, dict):
        items = sorted((stable_repr(k), stable_repr(v)) for k, v in x.items())
        return "{" + ", ".join(f"{k}: {v}" for k, v in items) + "}"
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        fields = ", ".join(f"{f.name}={stable_repr(getattr(x, f.name))}" for f in dataclasses.fields(x))
        return f"{type(x).__qualname__}({fields})"
    if isinstance(x, tuple) and hasattr(x, "_fields"):
        return f"{type(x).__qualname__}({', '.join(f'{n}={stable_repr(v)}' for n, v in zip(x._fields, x))})"
    if isinstance(x, (tuple, list)):
        return f"{type(x).__name__}({', '.join(map(stable_repr, x))})"
    return repr(x)


@functools.lru_cache(maxsize=1)
def _default_devices() -> frozenset:
    return frozenset(jax.devices()[:1])


def _plain_leaf(x) -> bool:
    """An argument leaf an executable compiled here can take (no tracer, default device)."""
    if isinstance(x, jax.core.Tracer):
        return False
    if isinstance(x, jax.Array):
        try:
            return x.devices() == _default_devices()
        except Exception:  # deleted or not addressable: let jax.jit say what is wrong
            return False
    return True


class CachedJit:
    """``jax.jit(fn, static_argnames=...)`` with the disk cache of the module docstring."""

    def __init__(self, fn, static_argnames=()):
        self._fn = fn
        self._static = tuple((static_argnames,) if isinstance(static_argnames, str) else static_argnames)
        self._jit = jax.jit(fn, static_argnames=self._static)
        self._sig = inspect.signature(fn)
        if any(p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD) for p in self._sig.parameters.values()):
            raise TypeError(f"cached_jit: {fn.__qualname__} takes *args or **kwargs")
        self._mem: dict = {}
        self._name = f"{fn.__module__}.{fn.__qualname__}"
        functools.update_wrapper(self, fn)

    # what tests and callers use of a jitted function
    def _cache_size(self) -> int:
        return self._jit._cache_size() + len(self._mem)

    def lower(self, *args, **kwargs):
        return self._jit.lower(*args, **kwargs)

    def __call__(self, *args, **kwargs):
        if _STATE["dir"] is None:
            return self._jit(*args, **kwargs)
        bound = self._sig.bind(*args, **kwargs)
        bound.apply_defaults()
        static = {n: bound.arguments[n] for n in self._static if n in bound.arguments}
        names = [n for n in bound.arguments if n not in static]
        dyn = tuple(bound.arguments[n] for n in names)
        leaves, tree = jax.tree.flatten(dyn)
        if not all(_plain_leaf(x) for x in leaves):
            return self._jit(*args, **kwargs)
        static_repr = stable_repr(static)
        if " at 0x" in static_repr:
            return self._jit(*args, **kwargs)
        avals = tuple((a.shape, str(a.dtype), a.weak_type) for a in map(api_util.shaped_abstractify, leaves))
        key = (tuple(names), static_repr, str(tree), avals, bool(jax.config.jax_enable_x64))
        exe = self._mem.get(key)
        if exe is None:
            exe = self._load_or_compile(key, static, names, dyn)
        try:
            return exe(*dyn)
        except jax.errors.JaxRuntimeError:
            if not isinstance(exe, _Checked) or exe.ok:
                raise
            exe.path.unlink(missing_ok=True)  # a loaded entry that does not run: compile afresh
            self._mem[key] = fresh = self._compile(static, names, dyn, exe.name, exe.path)
            return fresh(*dyn)

    def _load_or_compile(self, key, static, names, dyn):
        with _GUARD:
            lock = _LOCKS.setdefault((self._name, key), threading.Lock())
        with lock:  # one compilation per signature, whichever thread asks first
            exe = self._mem.get(key)
            if exe is not None:
                return exe
            digest = hashlib.sha256(repr((_environment(), self._name, key)).encode()).hexdigest()[:40]
            path = _STATE["dir"] / f"{self._fn.__name__}-{digest}.exe"
            name = f"{self._fn.__name__}__{digest[:12]}"
            exe = _read(path)
            exe = self._compile(static, names, dyn, name, path) if exe is None else _Checked(exe, path, name)
            self._mem[key] = exe
            return exe

    def _compile(self, static, names, dyn, name: str, path: Path):
        """Compile (named after the entry, so JAX's own cache never hands back an executable of
        another entry) and write the executable, unless it came from JAX's cache: XLA:CPU cannot
        serialize an executable it deserialized (its kernels are left out), so such an entry
        would fail to run."""
        fn = self._fn

        def call(*values):
            return fn(**static, **dict(zip(names, values)))

        call.__name__ = call.__qualname__ = name
        _TLS.hit = False
        _TLS.compiling = True
        try:
            exe = jax.jit(call).lower(*dyn).compile()
        finally:
            _TLS.compiling = False
        if not _TLS.hit:
            _write(path, exe)
        return exe


_TLS = threading.local()


def _on_event(event: str, **_):
    if event == "/jax/compilation_cache/cache_hits" and getattr(_TLS, "compiling", False):
        _TLS.hit = True


jax.monitoring.register_event_listener(_on_event)


class _Checked:
    """A loaded executable whose first call is waited for (``CachedJit.__call__`` replaces an
    entry that does not run: written by another build, or broken)."""

    def __init__(self, exe, path: Path, name: str):
        self.exe, self.path, self.name, self.ok = exe, path, name, False

    def __call__(self, *dyn):
        if self.ok:
            return self.exe(*dyn)
        out = jax.block_until_ready(self.exe(*dyn))
        self.ok = True
        return out


def _read(path: Path):
    try:
        with open(path, "rb") as fh:
            payload, in_tree, out_tree = pickle.load(fh)
        return serialize_executable.deserialize_and_load(payload, in_tree, out_tree)
    except Exception:  # absent, truncated, from another build: compile afresh
        return None


def _write(path: Path, exe) -> None:
    tmp = None
    try:
        blob = pickle.dumps(serialize_executable.serialize(exe))
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        with os.fdopen(fd, "wb") as fh:
            fh.write(blob)
        os.replace(tmp, path)
    except Exception:  # a read-only or full folder: run on without the entry
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)


def cached_jit(fn=None, *, static_argnames=()):
    """Decorator: ``@cached_jit`` or ``@cached_jit(static_argnames=("cfg",))``."""
    if fn is None:
        return functools.partial(cached_jit, static_argnames=static_argnames)
    return CachedJit(fn, static_argnames)
