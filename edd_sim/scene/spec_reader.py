"""Typed, checked values out of YAML mappings, each error naming the file and the field: :class:`SpecReader`,
and the field kinds that make a frozen dataclass a schema (:func:`span`, :func:`number`, :func:`text`,
:func:`section`, :func:`rules`, :func:`custom` as ``field(metadata=...)``; :func:`read_rule` reads a dataclass
by them). The domain specs (:mod:`edd_sim.scene.spec`) and the shifts file are read with them.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Callable

import yaml

from edd_sim.errors import EddSimError


class SpecError(EddSimError):
    """A malformed spec: the message names the file, the field and what is allowed."""


def read_yaml(path: Path, error: type[Exception] | None = None):
    """The parsed YAML file, or ``error`` (SpecError by default) naming the file."""
    error = error or SpecError
    try:
        return yaml.safe_load(Path(path).read_text())
    except yaml.YAMLError as exc:
        raise error(f"{path}: not valid YAML: {exc}") from None
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror}") from None


# ---------------------------------------------------------------- reading YAML values
class SpecReader:
    """Reads typed values out of a YAML mapping, naming the file and field on error."""

    def __init__(self, path: str, data: Any, prefix: str = ""):
        self.path, self.prefix = path, prefix
        if not isinstance(data, dict):
            self.fail("", f"expected a mapping, got {type(data).__name__}")
        self.data = data

    def fail(self, name: str, message: str) -> None:
        where = f"{self.prefix}{name}".rstrip(".") or "<top level>"
        raise SpecError(f"{self.path}: field '{where}': {message}")

    def child(self, name: str, default: Any = ...) -> "SpecReader":
        return SpecReader(self.path, self.get(name, default), f"{self.prefix}{name}.")

    def get(self, name: str, default: Any = ...) -> Any:
        if name not in self.data:
            if default is ...:
                self.fail(name, "is required")
            return default
        return self.data[name]

    def check_keys(self, allowed: tuple[str, ...]) -> None:
        unknown = sorted(set(self.data) - set(allowed))
        if unknown:
            self.fail(unknown[0], f"unknown field; allowed: {', '.join(allowed)}")

    def number(self, name: str, *, default: Any = ..., lo: float = -1e9, hi: float = 1e9) -> float:
        value = self.get(name, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= hi:
            self.fail(name, f"expected a number in [{lo:g}, {hi:g}], got {value!r}")
        return float(value)

    def text(self, name: str, default: Any = ..., choices: tuple[str, ...] | None = None) -> str:
        value = self.get(name, default)
        if not isinstance(value, str) or (choices and value not in choices):
            allowed = f"one of {', '.join(choices)}" if choices else "a string"
            self.fail(name, f"expected {allowed}, got {value!r}")
        return value

    def span(self, name: str, *, default: Any = ..., lo: float = -1e9, hi: float = 1e9, integer: bool = False) -> tuple:
        """A [min, max] pair (a single number means min = max)."""
        value = self.get(name, default)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            value = [value, value]
        kind = "integers" if integer else "numbers"
        ok = (
            isinstance(value, (list, tuple))
            and len(value) == 2
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
            and (not integer or all(float(v).is_integer() for v in value))
            and lo <= value[0] <= value[1] <= hi
        )
        if not ok:
            self.fail(name, f"expected [min, max] {kind} with {lo:g} <= min <= max <= {hi:g}, got {value!r}")
        return tuple(int(v) for v in value) if integer else tuple(float(v) for v in value)


# ---------------------------------------------------------------- field kinds (dataclass metadata)
# A field's reader: (reader of the enclosing mapping, the field's name, its default or ...) -> the value.
FieldReader = Callable[[SpecReader, str, Any], Any]


def custom(read: FieldReader, default: Any = ...) -> dict:
    """Metadata of a field read by ``read``; ``default`` (``...``: the dataclass's default, else required)
    is what an absent field reads as."""
    return {"spec": read, "default": default}


def span(lo: float, hi: float, *, default: Any = ..., integer: bool = False) -> dict:
    """A ``[min, max]`` pair with ``lo <= min <= max <= hi`` (a single number means min = max)."""
    return custom(lambda r, name, d: r.span(name, default=d, lo=lo, hi=hi, integer=integer), default)


def number(lo: float, hi: float, *, default: Any = ..., convert: Callable = float) -> dict:
    """A number in ``[lo, hi]``, passed through ``convert``."""
    return custom(lambda r, name, d: convert(r.number(name, default=d, lo=lo, hi=hi)), default)


def text(default: Any = ..., choices: tuple[str, ...] | Callable[[], tuple[str, ...]] | None = None,
         check: Callable[[str], str | None] | None = None) -> dict:
    """A string, one of ``choices`` (a tuple, or a function giving it when read) when given; ``check(value)``
    returns what is wrong with it, or None."""
    def read(r: SpecReader, name: str, d: Any) -> str:
        value = r.text(name, d, choices() if callable(choices) else choices)
        problem = check(value) if check else None
        if problem:
            r.fail(name, problem)
        return value

    return custom(read, default)


def section(parse: type | Callable[[SpecReader], Any], default: Any = ...) -> dict:
    """A nested mapping, read by ``parse(reader)`` (a rule dataclass: :func:`read_rule` of it). Absent, it
    reads ``default`` when that is a mapping; any other default (the dataclass's) is used as it is."""
    def read(r: SpecReader, name: str, d: Any) -> Any:
        if name not in r.data and d is not ... and not isinstance(d, dict):
            return d
        child = r.child(name, d)
        return read_rule(parse, child) if isinstance(parse, type) else parse(child)

    return custom(read, default)


def rules(cls: type, what: str, default: Any = ..., check: Callable | None = None) -> dict:
    """A list of ``cls`` mappings (``null`` or empty: ``default`` when there is one); ``check(reader, rule,
    earlier)`` may refuse a rule given the rules before it."""
    def read(r: SpecReader, name: str, d: Any) -> tuple:
        items = r.get(name, d)
        if not items and d is not ...:
            items = d
        if not isinstance(items, (list, tuple)):
            r.fail(name, f"expected a list of {what}")
        out: list = []
        for i, item in enumerate(items):
            reader = SpecReader(r.path, item, f"{r.prefix}{name}[{i}].")
            rule = read_rule(cls, reader)
            if check:
                check(reader, rule, out)
            out.append(rule)
        return tuple(out)

    return custom(read, default)


def _field_default(f: dataclasses.Field) -> Any:
    if f.metadata["default"] is not ...:
        return f.metadata["default"]
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return ...


def read_rule(cls: type, reader: SpecReader, **extra: Any) -> Any:
    """A ``cls`` from ``reader``'s mapping: any key that is not one of ``cls``'s spec fields is refused, then
    each spec field (a field with :func:`custom` metadata), in the dataclass's order, is read as its metadata
    says; ``extra`` fills fields that are not read from the spec."""
    spec_fields = [f for f in dataclasses.fields(cls) if "spec" in f.metadata]
    reader.check_keys(tuple(f.name for f in spec_fields))
    values = {f.name: f.metadata["spec"](reader, f.name, _field_default(f)) for f in spec_fields}
    return cls(**values, **extra)
