"""Test-wide settings."""

import os

# Tiny tensors on a shared 2-core machine: one thread per process is much faster than
# two fighting over the cores (torch reads this when it is first imported).
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import pytest  # noqa: E402

RENDERED_DOMAINS = ("Home", "MeetingRoom")


@pytest.fixture(scope="session")
def rendered_sequence(tmp_path_factory):
    """A tiny sequence ``edd-sim generate`` wrote (two domains, six 96x54 scenes each; about ten seconds),
    shared by the tests that read rendered data through other libraries. Read it, never write into it."""
    from edd_sim.data.generate import generate

    root = tmp_path_factory.mktemp("rendered-sequence")
    generate(list(RENDERED_DOMAINS), 6, seed=3, out=root, width=96, height=54, progress=False)
    return root
