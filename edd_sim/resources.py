"""Where the shipped data lives: ``scenes/`` and ``assets/`` from a checkout or a wheel."""

from __future__ import annotations

import os
from functools import lru_cache
from importlib import resources
from pathlib import Path

_CHECKOUT = Path(__file__).resolve().parent.parent


def _find(name: str) -> Path:
    if (_CHECKOUT / name / ".edd-sim").exists():  # a source checkout (editable install or not)
        return _CHECKOUT / name
    return Path(str(resources.files("edd_sim"))) / "shipped" / name  # installed as package data


def scenes_dir() -> Path:
    """The shipped domain specs, orders, shifts and sweeps (a user's own specs: :func:`edd_sim.scene.spec.spec_dirs`)."""
    return _find("scenes")


def assets_dir() -> Path:
    return _find("assets")


def cache_dir() -> Path:
    """Built meshes and other derived files (``EDD_SIM_CACHE`` or ~/.cache/edd-sim)."""
    return _made(os.environ.get("EDD_SIM_CACHE") or str(Path.home() / ".cache" / "edd-sim"))


@lru_cache(maxsize=16)
def _made(path: str) -> Path:
    """``path``, made once per process (a render process asks for the cache a dozen times a scene)."""
    folder = Path(path)
    folder.mkdir(parents=True, exist_ok=True)
    return folder
