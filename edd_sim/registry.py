"""One registry shape for every pluggable kind: methods, strategies, sources, corruptions, robots.

A :class:`Registry` maps names to entries (classes, functions, records). Every registry is used
the same way: ``REG.register(name)`` as a decorator (or ``REG.register(name, entry)``),
``REG.get(name)`` for one entry, ``REG.names()`` for what is there. It is also a read-only
mapping (``name in REG``, ``REG[name]``, ``list(REG)``). A name that is not registered is the
registry's error class with the one wording of :func:`edd_sim.errors.unknown`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Generic, TypeVar

from edd_sim.errors import EddSimError, unknown

T = TypeVar("T")


class Registry(Mapping[str, T], Generic[T]):
    """Named entries of one kind, registered by the modules that define them.

    Args:
        what: What a name is, for the error message (``"method"``, ``"segmentation source"``).
        error: The error class for an unknown name (an :class:`EddSimError`).
        hint: Appended to the unknown-name message in parentheses (where the names come from).
        first: Names listed first by :meth:`names`, in this order (built-ins); the others follow as registered.
        load: Called once before the first look-up, to import the modules that register the built-ins.
    """

    def __init__(self, what: str, error: type[EddSimError] = EddSimError, *, hint: str = "",
                 first: Sequence[str] = (), load: Callable[[], None] | None = None):
        self.what, self.error, self.hint, self.first = what, error, hint, tuple(first)
        self._entries: dict[str, T] = {}
        self._load = load

    def _loaded(self) -> dict[str, T]:
        if self._load is not None:
            load, self._load = self._load, None
            load()
        return self._entries

    def register(self, name: str, entry: T | None = None):
        """Register ``entry`` as ``name`` and return it; without ``entry``, a decorator that does so.

        A name registered again is replaced (a module imported twice, a test's own entry)."""
        if entry is not None:
            self._entries[name] = entry
            return entry

        def decorate(obj: T) -> T:
            self._entries[name] = obj
            return obj

        return decorate

    def get(self, name: str) -> T:  # type: ignore[override]  (Mapping.get's default is not offered)
        """The entry registered as ``name``; the registry's error naming the allowed names if there is none."""
        entries = self._loaded()
        if name not in entries:
            raise self.error(unknown(self.what, name, allowed=self.names(), hint=self.hint))
        return entries[name]

    def names(self) -> list[str]:
        """The registered names: those of ``first`` that are registered, in that order, then the others."""
        entries = self._loaded()
        return [n for n in self.first if n in entries] + [n for n in entries if n not in self.first]

    def __getitem__(self, name: str) -> T:
        return self._loaded()[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        return len(self._loaded())

    def __repr__(self) -> str:
        return f"Registry({self.what!r}: {', '.join(self.names())})"
