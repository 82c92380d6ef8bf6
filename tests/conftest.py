"""Test-wide settings."""

import os

# Tiny tensors on a shared 2-core machine: one thread per process is much faster than
# two fighting over the cores (torch reads this when it is first imported).
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import pytest  # noqa: E402


@pytest.fixture(autouse=True)
def _own_spec_search_path():
    """``--specs`` and spec files named on a command line extend the process's search path (so that
    worker processes see them): each test starts from, and leaves, the shipped specs alone (the folders a
    test adds are gone once it passes: pytest removes its tmp_path)."""
    from edd_sim.scene.spec import SPEC_FILES_ENV, get_spec

    names = ("EDD_SIM_SCENES", SPEC_FILES_ENV)
    kept = {name: os.environ.pop(name, None) for name in names}
    get_spec.cache_clear()
    yield
    for name in names:  # set inside the test by add_spec_dirs, not through monkeypatch
        os.environ.pop(name, None)
        if kept[name] is not None:
            os.environ[name] = kept[name]
    get_spec.cache_clear()


RENDERED_DOMAINS = ("Home", "MeetingRoom")


@pytest.fixture(scope="session")
def rendered_sequence(tmp_path_factory):
    """A tiny sequence ``edd-sim generate`` wrote (two domains, six 96x54 scenes each; about ten seconds),
    shared by the tests that read rendered data through other libraries. Read it, never write into it."""
    from edd_sim.data.generate import generate

    root = tmp_path_factory.mktemp("rendered-sequence")
    generate(list(RENDERED_DOMAINS), 6, seed=3, out=root, width=96, height=54, progress=False)
    return root
