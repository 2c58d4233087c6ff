import atexit
import os
import shutil
import tempfile

import pytest

# SuperLU_MT's OpenMP workers spin-wait under contention (PRACTICE.md); set before sksundae loads.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
# One BLAS thread: the dense blocks are small, and threads contend badly on a busy 2-core machine.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

# The far-field store (hexbem.cache) of the whole session, doctests and subprocesses included: a fresh
# temporary directory, never the user's cache (set, not setdefault: a HEXBEM_CACHE_DIR of the user's own
# must not receive test entries either). Shared by the tests, so a far field is computed once per session;
# a test that counts computations takes its own empty store (the fixture ``private_store``).
# Under pytest-xdist the workers inherit the controller's environment, so they all share its store (the
# store's own locks make concurrent use safe, tests/test_cache.py) and the controller removes it at the end.
_SESSION_STORE = os.environ.get("HEXBEM_TEST_SESSION_STORE")
if _SESSION_STORE is None:
    _SESSION_STORE = tempfile.mkdtemp(prefix="hexbem-test-store-")
    os.environ["HEXBEM_TEST_SESSION_STORE"] = _SESSION_STORE
    atexit.register(shutil.rmtree, _SESSION_STORE, ignore_errors=True)
os.environ["HEXBEM_CACHE_DIR"] = _SESSION_STORE


@pytest.fixture
def private_store(tmp_path, monkeypatch):
    """An empty far-field store for one test (``HEXBEM_CACHE_DIR`` points to it); returns its root."""
    root = tmp_path / "store"
    monkeypatch.setenv("HEXBEM_CACHE_DIR", str(root))
    return root
