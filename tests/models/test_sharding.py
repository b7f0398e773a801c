"""Sharded predictions (2 forced CPU devices, in a subprocess) equal unsharded ones; streaming;
threaded chunks equal a plain loop."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent(
    """
    import json
    import jax
    import numpy as np
    from pfmap_jax.models import sharding
    from pfmap_jax.data import database
    from pfmap_jax.data.readers import split_files
    from pfmap_jax.data.windows import WindowConfig, load_file
    from pfmap_jax.matching.candidates import matcher_for
    from pfmap_jax.models.pfmap import ModelConfig, PFMap
    from pfmap_jax.params import MapConfig
    from pfmap_jax.types import query_arrays

    window = WindowConfig(pred_len=12)
    # a small real database (one training file, subsampled) and a small real test batch,
    # so the two compilations stay cheap
    train = load_file(split_files("hotel", "train")[0], window)
    db = database.from_batch(train.take(np.arange(0, train.size, max(1, train.size // 400))))
    queries = load_file(split_files("hotel", "test")[0], window)
    batch = queries.take(np.arange(0, min(queries.size, 37)))  # not a multiple of the chunk
    # exact matching: the candidates are host-side inputs of the sharded call, whatever the
    # mode, and the exact kernel compiles in a tenth of the fast mode's slab kernel
    model = PFMap(db, matcher_for(db), cfg=ModelConfig(map=MapConfig(horizon=12), chunk=16, match_mode="exact"))

    plain = model.predict_local(batch)
    # the chunks (3 of 16 rows) on 3 threads against a plain loop on this thread
    threaded = PFMap(db, model.matcher, cfg=model.cfg, workers=3).predict_local(batch)
    looped = PFMap(db, model.matcher, cfg=model.cfg, workers=1).predict_local(batch)
    mesh = sharding.batch_mesh()
    sharded = sharding.predict_sharded(model, batch, mesh=mesh)
    streamed = [t for _, t, _ in sharding.predict_stream(model, iter([batch.take(np.arange(0, 10)),
                                                                      batch.take(np.arange(10, batch.size))]),
                                                         chunk=16, mesh=None)]
    fn = sharding.sharded_predict_chunk(model.cfg, mesh)
    head = batch.take(np.arange(16))
    cand, cand_mask, _ = model.candidates(head)
    q = jax.tree.map(np.asarray, query_arrays(head))
    out = fn(model.params, q, np.asarray(cand, np.float32), np.asarray(cand_mask))
    print(json.dumps({
        "devices": len(jax.devices()),
        "n": int(batch.size),
        "max_abs_sharded": float(np.max(np.abs(sharded - plain))),
        "equal_sharded": bool(np.array_equal(sharded, plain)),
        "max_abs_streamed": float(np.max(np.abs(np.concatenate(streamed) - plain))),
        "out_devices": len(out.traj.sharding.device_set),
        "finite": bool(np.isfinite(sharded).all()),
        "equal_threads": bool(np.array_equal(threaded, looped) and np.array_equal(plain, looped)),
    }))
    """
)


def test_sharded_equals_unsharded_on_two_cpu_devices():
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2").strip()
    env["JAX_PLATFORMS"] = "cpu"
    proc = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    assert res["devices"] == 2
    assert res["out_devices"] == 2  # the outputs really are split over both devices
    assert res["finite"]
    assert res["max_abs_sharded"] <= 1e-5, res
    assert res["max_abs_streamed"] <= 1e-5, res
    assert res["equal_threads"], res  # threaded chunks give the same arrays as one loop
