"""The registry of continual-learning methods (``edd-sim train --method NAME``).

Adding a method is one module with a :class:`learners.methods.base.Method` subclass
decorated with :func:`register`; its options (``--opt KEY=VALUE``) are its ``options``.
"""

from __future__ import annotations

import importlib

from edd_sim.registry import Registry

from .base import FoldContext, Method, MethodError, Option

BUILTIN = ("er", "ft", "joint", "derpp", "ewc", "lwf", "duca", "darepp", "fedlgr", "vlm")
REGIME_METHOD = {"cl": "er", "ft": "ft", "joint": "joint"}


def _load_builtin() -> None:
    for name in BUILTIN:
        importlib.import_module(f"{__name__}.{name}")


METHODS: Registry[type[Method]] = Registry("method", MethodError, first=BUILTIN, load=_load_builtin)
"""The methods by name (``METHODS.get(name)``, ``METHODS.names()``): the built-in ones in their order, then
any others as registered."""


def register(cls: type[Method]) -> type[Method]:
    """Class decorator: ``METHODS.register(cls.name, cls)``, the method under its own ``name``."""
    if not cls.name:
        raise ValueError(f"{cls.__name__}: a method needs a name")
    return METHODS.register(cls.name, cls)


def resolve_options(name: str, given: dict) -> dict:
    """The method's options with ``given`` (strings from the CLI or typed values) checked and applied."""
    cls = METHODS.get(name)
    out = {}
    for key, value in (given or {}).items():
        if key not in cls.options:
            have = f"its options: {', '.join(cls.options)}" if cls.options else "it takes none"
            raise MethodError(f"--opt {key}: not an option of method {name!r} ({have})")
        out[key] = cls.options[key].parse(name, key, value)
    return out


def build_method(name: str, given: dict | None = None) -> Method:
    return METHODS.get(name)(resolve_options(name, given or {}))


__all__ = ["METHODS", "REGIME_METHOD", "FoldContext", "Method", "MethodError", "Option", "build_method",
           "register", "resolve_options"]
