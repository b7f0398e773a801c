"""Dataset-wide checks (``python -m pytest -m slow``): the committed results are current.

Re-scores every method of results/table2.csv at horizon 12 with the committed code and
requires the same figures (to the CSV's 4 decimals; collisions included), and checks every prediction is finite.
"""
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pfmap_jax.harness.evaluate import evaluate

TABLE = Path(__file__).resolve().parents[2] / "results" / "table2.csv"


@pytest.mark.slow
def test_table2_is_reproduced_by_the_committed_code():
    committed = pd.read_csv(TABLE)
    committed = committed[committed.horizon == 12]
    methods = sorted(committed.method.unique())
    ev = evaluate(methods, horizons=[12], progress=False)
    fresh = ev.table.set_index(["scene", "method"])
    for r in committed.itertuples():
        row = fresh.loc[(r.scene, r.method)]
        assert int(row["n"]) == r.n
        for col in ["ade", "fde", "success_1_2s", "success_final", "col_gt", "col_pred"]:
            assert abs(row[col] - getattr(r, col)) < 6e-5, (r.scene, r.method, col)
    assert np.isfinite(ev.table[["ade", "fde"]].to_numpy()).all()
