"""Where torch runs: the device a ``--device`` option names, the CPU thread count, glibc's malloc.

Imports nothing heavy: torch is imported inside the functions that need it, so a module that
imports this one stays importable without torch. A device that does not exist here is a
:class:`DeviceError` (a user error) naming ``--device`` and what is allowed.
"""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager

from edd_sim.errors import EddSimError


class DeviceError(EddSimError):
    """A ``--device`` that this machine does not have or torch does not know."""


def device(name: str):
    """The torch device that a ``--device`` value names.

    Args:
        name: ``auto`` (CUDA where available, else CPU), ``cpu``, ``cuda`` or ``cuda:N``.

    Returns:
        A ``torch.device``.

    Raises:
        DeviceError: ``name`` is none of those, or names a CUDA device this machine lacks.
    """
    import torch

    cuda = torch.cuda.is_available()
    if name == "auto":
        return torch.device("cuda" if cuda else "cpu")
    try:
        found = torch.device(name)
    except (RuntimeError, TypeError):
        found = None
    if found is None or found.type not in ("cpu", "cuda"):
        raise DeviceError(f"--device {name!r}: expected auto, cpu or cuda[:N]")
    if found.type == "cuda" and (not cuda or (found.index or 0) >= torch.cuda.device_count()):
        have = f"{torch.cuda.device_count()} CUDA device(s)" if cuda else "no CUDA device (torch.cuda.is_available() is False)"
        raise DeviceError(f"--device {name}: this machine has {have}; use --device cpu or auto")
    return found


_MALLOC_TUNED = False


def keep_freed_memory() -> bool:
    """Ask glibc's malloc to keep freed memory for reuse instead of handing it back to the kernel at once.

    The frozen trunk's forward pass over a dataset frees and allocates tens of MB per batch; by default
    glibc returns them to the kernel and faults them in again, and the page faults then cost a large part
    of the run (``benchmarks/bench_malloc.py`` measures both settings, with the same predictions).
    Process-wide and idempotent; glibc only (elsewhere, or with ``EDD_SIM_MALLOC=default``, nothing
    changes).

    Returns:
        Whether the setting holds in this process.
    """
    global _MALLOC_TUNED
    if _MALLOC_TUNED:
        return True
    if os.environ.get("EDD_SIM_MALLOC", "") == "default" or not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    m_trim_threshold, m_top_pad, m_mmap_threshold = -1, -2, -3  # <malloc.h>
    _MALLOC_TUNED = bool(libc.mallopt(m_mmap_threshold, 32 << 20) and libc.mallopt(m_trim_threshold, 1 << 30)
                         and libc.mallopt(m_top_pad, 64 << 20))
    return _MALLOC_TUNED


@contextmanager
def torch_threads(n: int, *, load: bool = True):
    """Use ``n`` torch CPU threads inside the block, restoring the previous count afterwards.

    Args:
        n: The intra-op thread count; 0 leaves it as it is.
        load: True imports torch and calls :func:`keep_freed_memory` (the training and evaluation loops).
            False does nothing where torch has not been imported yet: for code whose arrays are numpy
            unless a plug-in brings torch in (the views of one image, which are tiny tensors and run
            fastest on one thread).
    """
    torch = sys.modules.get("torch")
    if torch is None and not load:
        yield
        return
    if load:
        import torch

        keep_freed_memory()
    old = torch.get_num_threads()
    if n:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)
