"""Test-wide settings."""

import os

# Tiny tensors on a shared 2-core machine: one thread per process is much faster than
# two fighting over the cores (torch reads this when it is first imported).
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import pytest  # noqa: E402


@pytest.fixture(autouse=True)
def _own_spec_search_path(monkeypatch):
    """``--specs`` and spec files named on a command line extend the process's search path (so that
    worker processes see them): each test starts from, and leaves, the shipped specs alone."""
    from edd_sim.scene.spec import SPEC_FILES_ENV, get_spec

    for name in ("EDD_SIM_SCENES", SPEC_FILES_ENV):
        monkeypatch.delenv(name, raising=False)
    get_spec.cache_clear()
    yield
    get_spec.cache_clear()
