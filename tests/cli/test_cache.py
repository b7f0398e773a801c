"""The warm-start caches: JAX's persistent compilation cache and the kernels' executables
(``pfmap_jax.executables``) in PFMAP_CACHE_DIR (a temporary folder here, never the user's), written by
a first process, reused by the second, off with --no-cache or PFMAP_NO_CACHE=1."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from pfmap_jax.cli import cache

ROOT = Path(__file__).resolve().parents[2]


def _pfmap(args, env):
    return subprocess.run([sys.executable, "-c", "from pfmap_jax.cli import main; main()", *args], env=env,
                          capture_output=True, text=True, timeout=600)


def test_cache_folder_rules(monkeypatch, tmp_path):
    monkeypatch.setenv("PFMAP_CACHE_DIR", str(tmp_path / "c"))
    assert cache.cache_dir() == tmp_path / "c"
    monkeypatch.delenv("PFMAP_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache.cache_dir() == tmp_path / "xdg" / "pfmap_jax"
    for off in ("1", "yes", "true"):
        monkeypatch.setenv("PFMAP_NO_CACHE", off)
        assert cache.disabled_by_env() and cache.enable(tmp_path / "never") is None
    assert not (tmp_path / "never").exists()
    for on in ("", "0", "no"):
        monkeypatch.setenv("PFMAP_NO_CACHE", on)
        assert not cache.disabled_by_env()


def test_second_process_reuses_the_first_ones_entries(tmp_path):
    track = tmp_path / "t.txt"
    track.write_text("".join(f"{10 * t} {a} {0.4 * t} {float(a)}\n" for t in range(12) for a in (1, 2)))
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PFMAP_CACHE_DIR": str(tmp_path / "cache"), "PFMAP_NO_CACHE": ""}
    args = ["predict", "--input", str(track), "--method", "linear", "--out", str(tmp_path / "p.csv")]
    first = _pfmap(args, env)
    assert first.returncode == 0, first.stderr
    entries = sorted(p.name for p in (tmp_path / "cache" / "jax").iterdir())
    assert any(name.startswith("jit_linear") for name in entries), entries
    kernels = sorted(p.name for p in (tmp_path / "cache" / "aot").iterdir())  # pfmap_jax.executables's executables
    assert any(name.startswith("linear-") for name in kernels), kernels
    written = (tmp_path / "p.csv").read_bytes()
    second = _pfmap(args, env)
    assert second.returncode == 0, second.stderr
    assert (tmp_path / "p.csv").read_bytes() == written
    assert sorted(p.name for p in (tmp_path / "cache" / "jax").iterdir()) == entries  # every program found
    assert sorted(p.name for p in (tmp_path / "cache" / "aot").iterdir()) == kernels
    off = _pfmap(["--no-cache", *args], {**env, "PFMAP_CACHE_DIR": str(tmp_path / "off")})
    assert off.returncode == 0, off.stderr
    assert not (tmp_path / "off").exists()


def test_no_aot_keeps_jax_cache_alone(tmp_path):
    code = "from pfmap_jax.cli import cache; from pfmap_jax import executables; print(cache.enable(), executables.folder())"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PFMAP_CACHE_DIR": str(tmp_path), "PFMAP_NO_CACHE": ""}
    both = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert both.stdout.split() == [str(tmp_path / "jax"), str(tmp_path / "aot")]
    alone = subprocess.run([sys.executable, "-c", code], env={**env, "PFMAP_NO_AOT": "1"}, capture_output=True,
                           text=True, check=True)
    assert alone.stdout.split() == [str(tmp_path / "jax"), "None"]
