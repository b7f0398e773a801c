import os
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# The CLI turns on JAX's persistent compilation cache in the user's cache folder: never from a
# test. The tests that exercise the cache set both variables for their own subprocess.
os.environ["PFMAP_NO_CACHE"] = "1"
os.environ["PFMAP_CACHE_DIR"] = tempfile.mkdtemp(prefix="pfmap_test_cache_")


import pytest  # noqa: E402  (after the environment above, which JAX reads when it is first imported)

# The tests of each stage live in tests/<stage>/ (the package's folders); the tests of the
# package's top-level modules in tests/. This folder is on sys.path (pytest's rootdir
# conftest), so every test imports the shared hypothesis strategies as ``strategies``.


@pytest.fixture(scope="session")
def hotel8():
    """(window p = 8, hotel's test windows): the batch of the golden, leakage, sampler and
    bench tests (``scene_batch`` is cached: one windowing per process)."""
    from pfmap_jax.data.windows import WindowConfig, scene_batch

    window = WindowConfig(pred_len=8)
    return window, scene_batch("hotel", "test", window)


@pytest.fixture(scope="session")
def hotel8_pfmap(hotel8):
    """The pfmap model of hotel at p = 8 (its database, matcher and compiled chunks are the
    ones ``methods.make("pfmap", Context(window, scene="hotel"))`` uses)."""
    from pfmap_jax.methods import Context
    from pfmap_jax.methods.pfmap import model_from_context

    return model_from_context(Context(window=hotel8[0], scene="hotel"))
