"""Write tests/methods/golden/predictions.json: the golden replay of ``tests/methods/test_golden.py``.

    python tests/methods/golden/make_golden.py

Run it only when a change of the predictions is intended, and say so in the commit: the
file is the reference the golden test holds the code to. The inputs (which queries, which
masks, which junk) are defined once, in the test.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/methods/, for the test's inputs

import test_golden as g  # noqa: E402


def main() -> None:
    window, batch = g.golden_batch(g.WRITE_SEED)
    preds = g.predict_all(window, batch)
    head = {
        "scene": g.SCENE,
        "horizon": g.HORIZON,
        "atol_m": g.ATOL,
        "junk_seed": g.WRITE_SEED,
        "start_frame": batch.start_frame.tolist(),
        "agent_id": batch.agent_id.tolist(),
    }
    lines = [f"{json.dumps(k)}: {json.dumps(v)}" for k, v in head.items()]
    # one line per method and query: [p, 2] world coordinates, to the nanometre
    body = [f"  {json.dumps(name)}: [\n" + ",\n".join(f"   {json.dumps(np.round(row, 9).tolist())}" for row in p)
            + "\n  ]" for name, p in preds.items()]
    g.GOLDEN.write_text("{\n" + ",\n".join(lines) + ',\n"predictions": {\n' + ",\n".join(body) + "\n}\n}\n")
    print(f"wrote {g.GOLDEN} ({', '.join(preds)})")


if __name__ == "__main__":
    main()
