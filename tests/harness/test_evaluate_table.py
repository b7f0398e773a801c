"""evaluate's terminal table: one row per method, one column per scene and the avg, ADE/FDE."""
import pandas as pd

from pfmap_jax.harness.evaluate import COLUMNS, compact_table


def test_method_by_scene_table():
    rows = []
    for h in (8, 12):
        for m, base in (("cvm", 0.5), ("pfmap_plus", 0.25)):
            for i, s in enumerate(("eth", "hotel", "avg")):
                rows.append({"scene": s, "method": m, "horizon": h, "n": 10, "ade": base + i / 100 + h / 1000,
                             "fde": 2 * base, "success_1_2s": 1.0, "success_final": 0.5, "col_gt": 0.0,
                             "col_pred": 0.0})
    text = compact_table(pd.DataFrame(rows)[COLUMNS])
    lines = text.splitlines()
    assert lines[0] == "ADE/FDE (m), p = 8" and lines[4] == "ADE/FDE (m), p = 12"
    assert lines[1].split() == ["method", "eth", "hotel", "avg"]
    assert lines[2].split() == ["cvm", "0.508/1.000", "0.518/1.000", "0.528/1.000"]
    assert lines[7].split() == ["pfmap_plus", "0.262/0.500", "0.272/0.500", "0.282/0.500"]
    assert len(lines) == 8
