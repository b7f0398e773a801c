"""The public API: a literal sorted ``__all__`` of names that exist, none equal to a module's
name, the stage namespaces as attributes, and every pre-redesign ``pf.*`` name still there."""
import ast
import importlib
import pkgutil
import types
from pathlib import Path

import pfmap_jax as pf

INIT = Path(pf.__file__)
NAMESPACES = ("data", "harness", "maps", "matching", "methods", "models", "path", "tune")
# every name ``import pfmap_jax as pf`` offered before the redesign (issue 10)
OLD_NAMES = (
    "Batch", "Context", "DataError", "GridConfig", "MapConfig", "MapParams", "ModelConfig", "PFMap",
    "WindowConfig", "available_methods", "default_params", "distance_to_target", "evaluate", "fingerprint",
    "load_file", "make_method", "map_chunks", "params_from_json", "params_to_json", "predict_chunk",
    "read_obstacles", "read_trajectories", "relax_batch", "scene_batch", "split_files", "summarize",
    "to_local", "to_world", "windows_from_frame",
)


def _literal_all(path: Path) -> list:
    """``__all__`` of a module as written: it must be a literal list of strings."""
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "__all__" for t in node.targets):
            assert isinstance(node.value, ast.List), f"{path}: __all__ is not a literal list"
            assert all(isinstance(e, ast.Constant) and isinstance(e.value, str) for e in node.value.elts)
            return [e.value for e in node.value.elts]
    raise AssertionError(f"{path}: no __all__")


def _submodule_names(pkg) -> set:
    return {m.name for m in pkgutil.iter_modules(pkg.__path__)}


def test_all_is_a_literal_sorted_list_of_existing_names():
    names = _literal_all(INIT)
    assert names == sorted(names)
    assert len(set(names)) == len(names)
    assert names == list(pf.__all__)
    for name in names:
        assert hasattr(pf, name), name
        assert not isinstance(getattr(pf, name), types.ModuleType), name
    assert {"cvm", "linear"} <= set(pf.available_methods())


def test_internals_left_all_but_still_resolve():
    assert "map_chunks" not in pf.__all__ and "predict_chunk" not in pf.__all__
    for name in OLD_NAMES:
        assert hasattr(pf, name), name
    assert pf.map_chunks is importlib.import_module("pfmap_jax.threads").map_chunks
    assert pf.predict_chunk is importlib.import_module("pfmap_jax.models.pfmap").predict_chunk


def test_no_public_name_equals_a_module_name():
    assert not set(pf.__all__) & _submodule_names(pf)
    # and no package anywhere hides one of its submodules behind a function of that name
    for info in pkgutil.walk_packages(pf.__path__, "pfmap_jax."):
        mod = importlib.import_module(info.name)
        if not info.ispkg:
            continue
        for sub in _submodule_names(mod):
            if hasattr(mod, sub):
                assert isinstance(getattr(mod, sub), types.ModuleType), f"{info.name}.{sub} is shadowed"


def test_stage_namespaces_are_attributes_with_literal_sorted_all():
    for name in NAMESPACES:
        ns = getattr(pf, name)
        assert isinstance(ns, types.ModuleType) and ns.__name__ == f"pfmap_jax.{name}"
        names = _literal_all(Path(ns.__file__))
        assert names == sorted(names), name
        for n in names:
            assert hasattr(ns, n), f"pf.{name}.{n}"
    assert pf.path.distance_to_target is pf.distance_to_target
    assert pf.path.relax_batch is pf.relax_batch
