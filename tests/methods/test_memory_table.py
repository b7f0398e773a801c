"""The memory weights of ``pfmap_plus`` (``methods.plus.MEMORY_LOSO`` / ``MEMORY_POOLED``) are
the choice ``experiments/select_memory.py`` makes from its own validation rows
(``results/memory_selection.csv``), and no test split entered them."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import pandas as pd

from pfmap_jax.data.readers import file_stem, split_files
from pfmap_jax.methods.plus import MEMORY_KEYS, MEMORY_LOSO, MEMORY_POOLED

ROOT = Path(__file__).resolve().parents[2]


def _script():
    spec = importlib.util.spec_from_file_location("select_memory", ROOT / "experiments" / "select_memory.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_table_is_the_scripts_choice_on_validation():
    sm = _script()
    df = pd.read_csv(ROOT / "results" / "memory_selection.csv")
    for scene, scenes in sm.CHOSEN_ON.items():
        chosen, _ = sm.choose(df, scenes, "zara" if scene != "POOLED" else None)
        row = MEMORY_POOLED if scene == "POOLED" else MEMORY_LOSO[scene]
        assert {k: row[k] for k in MEMORY_KEYS} == chosen, scene
    for scene in ("eth", "hotel", "univ"):  # no memory, or no validation of it: 0
        assert not any(MEMORY_LOSO[scene].values())
    # every scored file was a validation file of its scene, never a test file of it
    for scene, g in df.groupby("scene"):
        val = {file_stem(p) for p in split_files(scene, "val")}
        test = {file_stem(p) for p in split_files(scene, "test")}
        assert set(g.file) <= val and not set(g.file) & test
        for files in g.memory:
            assert not set(files.split("+")) & test
