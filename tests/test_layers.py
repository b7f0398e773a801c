"""The package's shape (docs/architecture.md): imports run one way between the stages, no
cycles, heavy libraries only where they belong, small modules. Read from the source with
``ast`` (nothing is imported), so a violation names the file and the line."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "pfmap_jax"

# Stage of every module, by dotted-name prefix (longest match wins), and its rank: a
# module may import its own stage and any stage of a lower rank, nothing else.
STAGES = {
    "pfmap_jax.errors": ("base", 0),
    "pfmap_jax.types": ("base", 0),
    "pfmap_jax.grid": ("base", 0),
    "pfmap_jax.params": ("base", 0),
    "pfmap_jax.threads": ("base", 0),
    "pfmap_jax.executables": ("base", 0),
    "pfmap_jax.memo": ("base", 0),
    "pfmap_jax.maps": ("maps", 1),
    "pfmap_jax.path": ("path", 1),
    "pfmap_jax.matching": ("matching", 1),
    "pfmap_jax.motion": ("motion", 1),
    "pfmap_jax.models": ("models", 2),
    "pfmap_jax.data": ("data", 2),
    "pfmap_jax.methods": ("methods", 3),
    "pfmap_jax.tune": ("tune", 3),
    "pfmap_jax.harness": ("harness", 4),
    "pfmap_jax.cli": ("cli", 5),
    "pfmap_jax": ("api", 6),  # the package __init__: the user API re-exports every stage
}
# imports between two different stages of the same rank that the design allows
SAME_RANK = {
    ("matching", "maps"),  # Res weighs neighbours by the map's Imp (eqs. 1-2)
}
# the only imports not at the top of a module, each with its measured reason beside it
LAZY = {
    ("pfmap_jax.cli.show", "pfmap_jax.harness.plots"),
    ("pfmap_jax.cli.tune", "pfmap_jax.harness.fit_report"),
    ("pfmap_jax.cli.bench", "pfmap_jax.harness.bench"),
    ("pfmap_jax.cli.bench", "pfmap_jax.harness.bench_report"),
}
# third-party libraries confined to some stages
CONFINED = {
    "pandas": {"data", "harness"},
    "matplotlib": {"harness"},
    "scipy": {"path.reference"},
    "click": {"cli"},
    "tqdm": {"tune", "harness"},
}
MAX_LINES = 400
MAX_TOP_LEVEL = 8


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _stage(mod: str) -> tuple[str, int]:
    best = max((p for p in STAGES if mod == p or mod.startswith(p + ".")), key=len)
    return STAGES[best]


def _target(node, mod: str, path: Path) -> list[str]:
    """Dotted pfmap_jax modules an import statement names (a submodule where it is one)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name.split(".")[0] == "pfmap_jax"]
    if node.level:  # relative: resolve against this module's package
        pkg = mod.split(".") if path.name == "__init__.py" else mod.split(".")[:-1]
        base = ".".join(pkg[: len(pkg) - node.level + 1] + ([node.module] if node.module else []))
    else:
        base = node.module or ""
    if base.split(".")[0] != "pfmap_jax":
        return []
    out = []
    for a in node.names:
        sub = f"{base}.{a.name}"
        out.append(sub if sub in MODULES else base)
    return out


def _imports():
    """(importer, imported, line, top_level) for every pfmap_jax import in the package."""
    rows = []
    for mod, path in MODULES.items():
        tree = ast.parse(path.read_text())
        top = {id(n) for n in tree.body}
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                for tgt in _target(node, mod, path):
                    rows.append((mod, tgt, node.lineno, id(node) in top))
    return rows


IMPORTS = _imports()


def test_every_import_runs_down_the_stages():
    bad = []
    for src, dst, line, _ in IMPORTS:
        (s_stage, s_rank), (d_stage, d_rank) = _stage(src), _stage(dst)
        if s_stage == d_stage or d_rank < s_rank or (s_stage, d_stage) in SAME_RANK:
            continue
        bad.append(f"{src}:{line} imports {dst} ({s_stage} rank {s_rank} -> {d_stage} rank {d_rank})")
    assert not bad, "\n".join(bad)


def test_no_import_cycles():
    graph: dict[str, set] = {m: set() for m in MODULES}
    for src, dst, _, _ in IMPORTS:
        if dst != src:
            graph[src].add(dst)
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(n):] + [n]))
            if n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_lazy_imports_are_only_the_measured_ones():
    lazy = {(src, dst) for src, dst, _, top in IMPORTS if not top}
    assert lazy == LAZY, sorted(lazy ^ LAZY)
    for src, _ in LAZY:  # each says why, next to it
        text = MODULES[src].read_text()
        assert "measured" in text, src


@pytest.mark.parametrize("lib", sorted(CONFINED))
def test_heavy_libraries_stay_in_their_stages(lib):
    bad = []
    for mod, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else [])
            if any(n.split(".")[0] == lib for n in names):
                rel = mod.removeprefix("pfmap_jax.")
                if not any(rel == s or rel.startswith(s + ".") for s in CONFINED[lib]):
                    bad.append(f"{mod}:{node.lineno}")
    assert not bad, f"{lib} imported outside {sorted(CONFINED[lib])}: {bad}"


def test_small_modules_and_a_short_top_level():
    top = [p for p in ROOT.glob("*.py")]
    assert len(top) <= MAX_TOP_LEVEL, sorted(p.name for p in top)
    assert len([p for p in ROOT.iterdir() if p.is_dir() and (p / "__init__.py").is_file()]) >= 3
    long = []
    for mod, path in MODULES.items():
        text = path.read_text()
        if text.count("\n") > MAX_LINES and "Over 400 lines:" not in text:
            long.append(f"{mod} ({text.count(chr(10))} lines)")
    assert not long, f"modules over {MAX_LINES} lines without a reason at the top: {long}"


def test_import_is_light():
    """``import pfmap_jax`` loads no host library: pandas, matplotlib and tqdm come with the stage
    that uses them (checked in a fresh interpreter, so no other test's imports count)."""
    import subprocess
    import sys

    code = ("import sys, pfmap_jax; "
            "print(' '.join(m for m in ('pandas', 'matplotlib', 'tqdm') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"import pfmap_jax imports {out.stdout.strip()}"
