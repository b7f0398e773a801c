"""The kernels' executable cache (``pfmap_jax.executables``): off by default; once enabled, a call
compiles once per signature, writes the executable, and a fresh cache (a new process) loads
it without tracing; results equal plain ``jax.jit`` bit for bit; keys follow shapes, dtypes
and static arguments, and are the same in every process; tracers, bad entries and threads."""
from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pfmap_jax import executables

ROOT = Path(__file__).resolve().parents[1]
TRACES = []


def _body(x, w, *, n: int, tag: str = "a"):
    TRACES.append(tag)  # runs at trace time only
    return {"y": jnp.tanh(x @ w) * n, "s": jnp.sum(x, axis=-1)}


def _fresh():
    """A new wrapper of the same function: what a new process starts with."""
    return executables.CachedJit(_body, static_argnames=("n", "tag"))


@pytest.fixture
def enabled(tmp_path):
    executables.enable(tmp_path / "aot")
    yield tmp_path / "aot"
    executables.disable()


def _args(rows=5):
    rng = np.random.default_rng(0)
    return rng.normal(size=(rows, 3)).astype(np.float32), rng.normal(size=(3, 4)).astype(np.float32)


def test_disabled_is_plain_jit(tmp_path):
    assert executables.folder() is None
    x, w = _args()
    got = _fresh()(x, w, n=2)
    want = jax.jit(_body, static_argnames=("n", "tag"))(x, w, n=2)
    np.testing.assert_array_equal(got["y"], want["y"])


def test_compiles_once_writes_and_a_new_process_loads_without_tracing(enabled):
    x, w = _args()
    want = jax.jit(_body, static_argnames=("n", "tag"))(x, w, n=3)
    TRACES.clear()
    f = _fresh()
    a, b = f(x, w, n=3), f(x, w, n=3)
    assert TRACES == ["a"]  # one trace for two calls
    entries = sorted(enabled.iterdir())
    assert len(entries) == 1 and entries[0].name.startswith("_body-")
    TRACES.clear()
    c = _fresh()(x, w, n=3)  # positional and keyword static arguments share the entry
    assert TRACES == []
    for out in (a, b, c):
        np.testing.assert_array_equal(out["y"], want["y"])
        np.testing.assert_array_equal(out["s"], want["s"])
    assert sorted(enabled.iterdir()) == entries


def test_keys_follow_shapes_dtypes_and_static_arguments(enabled):
    x, w = _args()
    f = _fresh()
    f(x, w, n=1)
    f(x, w, n=2)  # another static value
    f(x, w, n=1, tag="b")  # another static argument
    f(*_args(7), n=1)  # another shape
    f(x.astype(np.float16), w, n=1)  # another dtype
    f(jnp.asarray(x), jnp.asarray(w), n=1)  # a device array of the same signature: no new entry
    assert len(list(enabled.iterdir())) == 5


def test_under_a_trace_it_is_the_plain_function(enabled):
    x, w = _args()
    f = _fresh()
    got = jax.vmap(lambda a: f(a, w, n=2)["y"])(x[:, None, :])[:, 0]
    np.testing.assert_allclose(got, jax.jit(_body, static_argnames=("n", "tag"))(x, w, n=2)["y"], rtol=1e-6)
    assert list(enabled.iterdir()) == []  # nothing compiled ahead for tracers


def test_a_bad_entry_is_compiled_again_and_rewritten(enabled):
    x, w = _args()
    _fresh()(x, w, n=4)
    (entry,) = enabled.iterdir()
    entry.write_bytes(b"not an executable")
    TRACES.clear()
    out = _fresh()(x, w, n=4)
    assert TRACES == ["a"]
    np.testing.assert_array_equal(out["y"], jax.jit(_body, static_argnames=("n", "tag"))(x, w, n=4)["y"])
    assert entry.read_bytes() != b"not an executable"


def test_threads_asking_at_once_compile_once(enabled):
    x, w = _args()
    f = _fresh()
    TRACES.clear()
    outs = [None] * 4

    def run(i):
        outs[i] = f(x, w, n=5)

    ts = [threading.Thread(target=run, args=(i,)) for i in range(4)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert TRACES == ["a"]
    for o in outs[1:]:
        np.testing.assert_array_equal(o["y"], outs[0]["y"])


def test_static_keys_are_the_same_in_every_process():
    code = ("from pfmap_jax import executables; from pfmap_jax.models.pfmap import ModelConfig; "
            "print(executables.stable_repr({'cfg': ModelConfig(), 's': frozenset('abcdefgh')}))")
    outs = {subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                           env={**os.environ, "PYTHONPATH": str(ROOT), "PYTHONHASHSEED": seed}).stdout
            for seed in ("1", "2", "3")}
    assert len(outs) == 1 and "frozenset({'a', 'b'" in outs.pop()


def test_no_star_arguments():
    with pytest.raises(TypeError, match="args or"):
        executables.CachedJit(lambda *a: a[0])


_SCRIPT = r"""
import pickle, sys
from pathlib import Path
import jax, jax.numpy as jnp, numpy as np
from jax.experimental import serialize_executable
from pfmap_jax import executables
mode, root = sys.argv[1], Path(sys.argv[2])
jax.config.update("jax_compilation_cache_dir", str(root / "jax"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
executables.enable(root / "aot")

def f(x):
    return {"y": jnp.tanh(x) / (1.0 + jnp.sum(x * x))}

x = np.linspace(-1, 1, 12, dtype=np.float32).reshape(3, 4)
want = np.tanh(x) / (1.0 + np.sum(x * x))
got = executables.CachedJit(f)(x)["y"]
np.testing.assert_allclose(np.asarray(got), want, rtol=1e-6)
entries = sorted(p.name for p in (root / "aot").iterdir())
if mode == "spoil":  # an executable JAX's cache handed back, serialized: it loads but cannot run
    (entry,) = entries
    name = "f__" + entry.split("-")[1][:12]
    g = lambda x: f(x)
    g.__name__ = g.__qualname__ = name
    exe = jax.jit(g).lower(x).compile()  # a hit in JAX's cache (same module name)
    (root / "aot" / entry).write_bytes(pickle.dumps(serialize_executable.serialize(exe)))
print(" ".join(entries))
"""


def test_entries_from_jax_cache_are_not_kept_and_a_spoilt_entry_is_replaced(tmp_path):
    """XLA:CPU cannot serialize an executable it loaded from JAX's cache: the entry loads, but
    does not run in the next process. The real failure, across processes: a first process writes
    an entry (and JAX's cache its program); a second spoils the entry with such an executable; a
    third loads it, finds it does not run, deletes it and returns the right numbers from JAX's
    cache without writing it back; so does a fourth."""
    def run(mode):
        r = subprocess.run([sys.executable, "-c", _SCRIPT, mode, str(tmp_path)], capture_output=True, text=True,
                           env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=300)
        assert r.returncode == 0, r.stderr[-3000:]
        return r.stdout.split()

    (first,) = run("plain")
    assert run("spoil") == [first]
    assert run("plain") == []  # the spoilt entry did not run: deleted, the numbers right (asserted inside)
    assert run("plain") == []  # compiled from JAX's cache: never written
