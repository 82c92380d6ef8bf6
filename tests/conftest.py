"""Test-wide settings."""

import os

# Tiny tensors on a shared 2-core machine: one thread per process is much faster than
# two fighting over the cores (torch reads this when it is first imported).
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
