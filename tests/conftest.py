import os
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# The CLI turns on JAX's persistent compilation cache in the user's cache folder: never from a
# test. The tests that exercise the cache set both variables for their own subprocess.
os.environ["PFMAP_NO_CACHE"] = "1"
os.environ["PFMAP_CACHE_DIR"] = tempfile.mkdtemp(prefix="pfmap_test_cache_")
