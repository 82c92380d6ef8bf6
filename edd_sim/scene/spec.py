"""Domain specs: one YAML file per domain under ``scenes/``, validated on load.

A spec declares what a domain's rooms look like and who is in them; the sampler
(:mod:`edd_sim.scene.sampling`) turns a spec and a seed into a SceneConfig. Every error
names the file, the field and what is allowed.

The dataclasses below are the spec's schema: each field's ``metadata`` (the field kinds of
:mod:`edd_sim.scene.spec_reader`, and :func:`palette`) says beside it how the YAML value is checked and
converted, and :func:`parse_spec` reads them all. A parsed :class:`DomainSpec` is frozen and picklable: the
process that resolves domain names hands it to the processes that render (:class:`SpecSearch` says where
names are looked up).
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import re
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import yaml

from edd_sim.constants import ACTIONS, MANNERSDB_FEATURES
from edd_sim.resources import assets_dir, scenes_dir
from edd_sim.scene.scene_config import Look
from edd_sim.scene.spec_reader import (SpecError, SpecReader, custom, number, read_rule, read_yaml, rules, section,
                                       span, text)

PLACEMENTS = ("wall", "corner", "center", "anywhere", "cluster", "front", "around", "row", "floor")
FLOOR_MATERIALS = ("wood", "carpet", "tiles", "concrete")
DOMAIN_ID = re.compile(r"^[A-Z][A-Za-z0-9]*(-[A-Za-z0-9]+)*$")
# Extra scene terms the norm modifiers may read besides the MannersDB features.
SCENE_TERMS = ("seated people", "people per 10 m2", "people near robot", "meeting")
ROBOT_PLACEMENTS = ("near_human", "in_group", "facing_group", "behind_human", "free")


def _palette_problem(value: str) -> str | None:
    palettes = load_palettes()
    if value and value not in palettes:
        return f"unknown palette {value!r}; defined in assets/palettes.yaml: {', '.join(sorted(palettes))}"
    return None


def palette(default: Any = ...) -> dict:
    """A field naming a palette of ``assets/palettes.yaml`` (empty: the recipe's own)."""
    return text(default, check=_palette_problem)


def _furniture_kind_problem(kind: str) -> str | None:
    from edd_sim.scene.assets import furniture_recipes

    kinds = set(furniture_recipes())
    return None if kind in kinds else f"unknown furniture kind {kind!r}; allowed: {', '.join(sorted(kinds))}"


def _feature_problem(feature: str) -> str | None:
    if feature in set(MANNERSDB_FEATURES) | set(SCENE_TERMS):
        return None
    return f"unknown feature {feature!r}; allowed: MannersDB features or {', '.join(SCENE_TERMS)}"


def _domain_id_problem(domain: str) -> str | None:
    if DOMAIN_ID.match(domain):
        return None
    return f"{domain!r} is not a domain id: CamelCase words joined by '-', no '_' or spaces"


def _robot_models() -> tuple[str, ...]:
    from edd_sim.scene.assets import ROBOT_MODELS

    return tuple(ROBOT_MODELS)


def _furniture_size(r: SpecReader, name: str, default: Any):
    """``size: {length, depth, height}`` ranges overriding the recipe's (absent: None)."""
    if name not in r.data:
        return default
    s = r.child(name)
    s.check_keys(("length", "depth", "height"))
    return (s.span("length", lo=0.05, hi=20), s.span("depth", lo=0.05, hi=20), s.span("height", lo=0.005, hi=4))


def _formation(r: SpecReader, name: str, default: Any) -> tuple[str, ...]:
    formation = r.get(name, list(default))
    if not isinstance(formation, list) or not formation or any(v not in ("circle", "semicircle") for v in formation):
        r.fail(name, f"expected a list of circle/semicircle, got {formation!r}")
    return tuple(formation)


def _placement(r: SpecReader, name: str, default: Any) -> dict[str, float]:
    """Where the robot stands: a probability per :data:`ROBOT_PLACEMENTS` (absent: 0), summing to 1."""
    pl = r.child(name, default)
    pl.check_keys(ROBOT_PLACEMENTS)
    placement = {k: pl.number(k, default=0.0, lo=0, hi=1) for k in ROBOT_PLACEMENTS}
    if abs(sum(placement.values()) - 1) > 1e-6:
        r.fail(name, f"probabilities must sum to 1, got {sum(placement.values()):g}")
    return placement


def _offsets(r: SpecReader, name: str, default: Any) -> dict[str, float]:
    """Action -> offset in [-4, 4] added to the norm model's score."""
    offsets = r.get(name, default) or {}
    if not isinstance(offsets, dict):
        r.fail(name, "expected a mapping from action to offset")
    values = SpecReader(r.path, offsets, f"{r.prefix}{name}.")
    out = {}
    for action in offsets:
        if action not in ACTIONS:
            r.fail(f"{name}.{action}", f"unknown action; allowed: {', '.join(ACTIONS)}")
        out[action] = values.number(action, lo=-4, hi=4)
    return out


def _after_its_target(reader: SpecReader, rule: "FurnitureRule", earlier: list) -> None:
    """``front``/``around`` rules attach to the kind of an earlier rule."""
    if rule.place in ("front", "around") and rule.target not in {r.kind for r in earlier}:
        reader.fail("target", f"placement {rule.place!r} needs the kind of an earlier furniture rule, "
                              f"got {rule.target!r}")


# ---------------------------------------------------------------- the schema
Range = tuple[float, float]


@dataclass(frozen=True)
class FurnitureRule:
    kind: str = field(metadata=text(check=_furniture_kind_problem))
    count: tuple[int, int] = field(metadata=span(0, 60, integer=True))
    place: str = field(metadata=text("anywhere", PLACEMENTS))  # one of PLACEMENTS
    target: str = field(default="", metadata=text())  # for front/around: the furniture kind they attach to
    # overrides the recipe's size ranges
    size: tuple[Range, Range, Range] | None = field(default=None, metadata=custom(_furniture_size))
    palette: str = field(default="", metadata=palette())  # palette name; empty uses the recipe's default
    seats: int = field(default=0, metadata=number(0, 12, convert=int))  # number of people who can sit on one item


@dataclass(frozen=True)
class GroupRule:
    prob: float = field(metadata=number(0, 1))
    size: tuple[int, int] = field(metadata=span(2, 8, integer=True))
    radius: Range = field(metadata=span(0.3, 2.5))
    formation: tuple[str, ...] = field(default=("circle",), metadata=custom(_formation))


@dataclass(frozen=True)
class Population:
    adults: tuple[int, int] = field(metadata=span(0, 30, integer=True))
    children: tuple[int, int] = field(metadata=span(0, 10, default=(0, 0), integer=True))
    dogs: tuple[int, int] = field(metadata=span(0, 5, default=(0, 0), integer=True))
    cats: tuple[int, int] = field(metadata=span(0, 5, default=(0, 0), integer=True))
    group: GroupRule = field(metadata=section(GroupRule, {"prob": 0.0, "size": [3, 3], "radius": [0.5, 1.0]}))
    # probability that a non-group adult sits when a seat is free
    seated: float = field(metadata=number(0, 1, default=0.0))
    height_adult: Range = field(default=(1.55, 1.95), metadata=span(1.3, 2.1))
    height_child: Range = field(default=(0.95, 1.35), metadata=span(0.7, 1.5))
    clothes_palette: str = field(default="clothes_casual", metadata=palette())


@dataclass(frozen=True)
class RobotRule:
    model: str = field(metadata=text("pepper", _robot_models))
    # Probabilities of where the robot stands relative to the people (sum to 1).
    placement: dict[str, float] = field(metadata=custom(_placement))
    # distance to the target person / group rim for near placements
    distance: Range = field(metadata=span(0.3, 20))


@dataclass(frozen=True)
class CameraRule:
    height: Range = field(metadata=span(1.0, 8))
    fovy: Range = field(metadata=span(20, 120))
    pitch: Range = field(metadata=span(0, 89))  # degrees below horizontal
    jitter: float = field(metadata=number(0, 2, default=0.0))  # metres of position jitter
    # corner | end (a corridor's far end)
    mount: str = field(default="corner", metadata=text(choices=("corner", "end")))


@dataclass(frozen=True)
class LightingRule:
    ambient: Range = field(metadata=span(0, 2))
    sun: Range = field(metadata=span(0, 10))  # directional light strength
    color_temperature: Range = field(metadata=span(1500, 12000))  # kelvin
    lamps: tuple[int, int] = field(metadata=span(0, 12, default=(0, 0), integer=True))  # point lights under the ceiling


@dataclass(frozen=True)
class NormTerm:
    action: str = field(metadata=text(choices=ACTIONS))
    feature: str = field(metadata=text(check=_feature_problem))  # a MannersDB raw feature name or one of SCENE_TERMS
    coef: float = field(metadata=number(-4, 4))  # added per unit of the feature (binary features: when true)


@dataclass(frozen=True)
class Norms:
    offsets: dict[str, float] = field(default_factory=dict, metadata=custom(_offsets))
    terms: tuple[NormTerm, ...] = field(default=(), metadata=rules(NormTerm, "norm terms"))


@dataclass(frozen=True)
class RoomRule:
    width: Range = field(metadata=span(1.5, 60))
    depth: Range = field(metadata=span(1.5, 60))
    height: Range = field(metadata=span(2, 8))
    wall_palette: str = field(metadata=palette())
    floor_palette: str = field(metadata=palette())
    floor_material: str = field(metadata=text("wood", FLOOR_MATERIALS))
    doors: tuple[int, int] = field(metadata=span(0, 6, default=(1, 1), integer=True))
    windows: tuple[int, int] = field(metadata=span(0, 8, default=(0, 2), integer=True))


# The knobs of a spec's ``look:`` and their allowed ranges (docs/scenes.md, docs/look.md).
LOOK_RANGES: dict[str, tuple[float, float]] = {
    "exposure": (-2.0, 2.0),  # stops, added to the renderer's (--exposure)
    "white_balance": (2500.0, 10000.0),  # kelvin drawn as white
    "contrast": (0.5, 2.0),  # slope of the tone curve around mid grey
}


def parse_look(reader: SpecReader) -> Look:
    """The spec's ``look:`` mapping as a :class:`Look` (absent or empty: the default look); a knob outside
    :data:`LOOK_RANGES` or an unknown one is a SpecError naming the file and the field."""
    reader.check_keys(tuple(LOOK_RANGES))
    default = Look()
    return Look(**{name: reader.number(name, default=getattr(default, name), lo=lo, hi=hi) for name,
                   (lo, hi) in LOOK_RANGES.items()})


@dataclass(frozen=True)
class DomainSpec:
    domain: str = field(metadata=text(check=_domain_id_problem))
    description: str = field(metadata=text(""))
    style: str = field(metadata=text("office", ("home", "office")))  # home | office
    room: RoomRule = field(metadata=section(RoomRule))
    furniture: tuple[FurnitureRule, ...] = field(metadata=rules(FurnitureRule, "furniture rules",
                                                                check=_after_its_target))
    population: Population = field(metadata=section(Population))
    robot: RobotRule = field(metadata=section(RobotRule))
    music: float = field(metadata=number(0, 1, default=0.0))
    camera: CameraRule = field(metadata=section(CameraRule))
    lighting: LightingRule = field(metadata=section(LightingRule))
    norms: Norms = field(metadata=section(Norms, {}))
    path: str = ""  # the file it was read from
    look: Look = field(default=Look(), metadata=section(parse_look, {}))  # its camera


def parse_spec(data: Any, path: str) -> DomainSpec:
    """The :class:`DomainSpec` of a spec's parsed YAML ``data`` (read from ``path``, named in every error).

    Raises:
        SpecError: The first field that is missing, unknown or out of bounds, naming the file, the field
            and what is allowed.
    """
    return read_rule(DomainSpec, SpecReader(path, data), path=path)


def load_spec(path: str | Path) -> DomainSpec:
    """The checked spec of one file, read now."""
    return parse_spec(read_yaml(Path(path)), str(path))


# ---------------------------------------------------------------- where domain ids are looked up
SCENES_ENV = "EDD_SIM_SCENES"  # a user's folders of specs (os.pathsep-separated): read when names are looked up


def _file_version(path: Path) -> tuple | None:
    """(resolved path, mtime, size) of a file, or None when it cannot be read."""
    try:
        st = Path(path).stat()
    except OSError:
        return None
    return (str(Path(path).resolve()), st.st_mtime_ns, st.st_size)


_DECLARED: dict[tuple, str] = {}  # (path, mtime, size) -> the domain it declares


def _declared_domain(path: Path) -> str:
    """The ``domain`` of a spec file, parsed once per version of the file (a sweep's trials and checks ask
    for every spec's domain each time they load a dataset: two dozen YAML files)."""
    key = _file_version(path)  # None: read_yaml says what is wrong with it
    if key in _DECLARED:
        return _DECLARED[key]
    data = read_yaml(path) or {}
    domain = data.get("domain") if isinstance(data, dict) else None
    if domain is None:
        raise SpecError(f"{path}: field 'domain': is required")
    if key is not None:
        _DECLARED[key] = domain
    return domain


def _folder_specs(folders) -> list[Path]:
    """The spec files of ``folders``: every ``*.yaml`` but the orders and shifts files."""
    return [p for d in folders if d.is_dir() for p in sorted(d.glob("*.yaml"))
            if p.name not in ("sequences.yaml", "shifts.yaml")]


def _by_domain(paths) -> dict[str, Path]:
    """Domain id -> the first of ``paths`` declaring it; another file declaring the same id is an error."""
    found: dict[str, Path] = {}
    for path in dict.fromkeys(paths):
        domain = _declared_domain(path)
        if domain in found and found[domain].resolve() != path.resolve():
            raise SpecError(f"{path}: field 'domain': {domain!r} is already declared by {found[domain]}; "
                            "give this spec another domain id")
        found.setdefault(domain, path)
    return found


@lru_cache(maxsize=None)
def _parsed(path: str, version: tuple | None) -> DomainSpec:
    return load_spec(path)


@dataclass(frozen=True)
class SpecSearch:
    """Where domain ids are looked up: the folders ``dirs`` (``--specs``), then those of ``EDD_SIM_SCENES``
    (read at each look-up), then the shipped ``scenes/``; and the spec ``files`` named on a command line.

    Immutable and picklable. The current one (:func:`current_search`, set for a block by :func:`using_specs`;
    a command's: its ``--specs`` and the spec files it was given) is what :func:`get_spec` and
    :func:`spec_files` read; a process that renders gets its DomainSpecs as data, not names."""

    dirs: tuple[str, ...] = ()
    files: tuple[str, ...] = ()

    def folders(self) -> list[Path]:
        """The folders searched, in order (the shipped ``scenes/`` last)."""
        extra = [*map(Path, self.dirs), *(Path(p) for p in os.environ.get(SCENES_ENV, "").split(os.pathsep) if p)]
        shipped = scenes_dir()
        return [*dict.fromkeys(p for p in extra if p.resolve() != shipped.resolve()), shipped]

    def spec_files(self) -> dict[str, Path]:
        """Domain id -> spec file, for every spec of :meth:`folders` and :attr:`files`."""
        return _by_domain([*_folder_specs(self.folders()), *map(Path, self.files)])

    def get(self, domain: str) -> DomainSpec:
        """The parsed spec of ``domain`` (the same object while its file is unchanged)."""
        files = self.spec_files()
        if domain not in files:
            where = ", ".join(str(d) for d in self.folders())
            raise SpecError(f"unknown domain {domain!r}; known: {', '.join(files)} (one YAML per domain in {where}; "
                            "or give the path of a spec file)")
        return _parsed(str(files[domain]), _file_version(files[domain]))

    def with_dirs(self, dirs) -> "SpecSearch":
        """This search with the folders ``dirs`` searched first (``--specs``)."""
        for d in dirs:
            if not Path(d).is_dir():
                raise SpecError(f"--specs {d}: not a folder of domain specs")
        return dataclasses.replace(self, dirs=tuple(dict.fromkeys([*map(str, dirs), *self.dirs])))

    def with_file(self, token: str, option: str = "--domains") -> "tuple[SpecSearch, str]":
        """(this search with the spec file ``token``, the domain it declares); the file is checked like a
        shipped spec, and its domain id must not be another file's."""
        path = Path(token).expanduser().resolve()
        if not path.is_file():
            raise SpecError(f"{option} {token}: no such spec file")
        spec = load_spec(path)
        files = self.spec_files()
        if spec.domain in files and files[spec.domain].resolve() != path:
            raise SpecError(f"{path}: field 'domain': {spec.domain!r} is already declared by {files[spec.domain]}; "
                            "give this spec another domain id")
        return dataclasses.replace(self, files=tuple(dict.fromkeys([*self.files, str(path)]))), spec.domain

    def resolve(self, tokens, option: str = "--domains") -> "tuple[SpecSearch, list[str]]":
        """(this search with the spec files among ``tokens``, their domain ids in order): each token is a
        domain id (checked: known, and its spec parses) or the path of a spec file (:meth:`with_file`)."""
        search, names = self, []
        for token in (str(t).strip() for t in tokens):
            if is_spec_path(token):
                search, name = search.with_file(token, option)
            else:
                search.get(token)
                name = token
            names.append(name)
        return search, names


_CURRENT: ContextVar[SpecSearch] = ContextVar("edd_sim_spec_search", default=SpecSearch())


def current_search() -> SpecSearch:
    """The :class:`SpecSearch` in force here: the innermost :func:`using_specs` block's, else ``SpecSearch()``
    (``EDD_SIM_SCENES`` and the shipped specs)."""
    return _CURRENT.get()


@contextmanager
def using_specs(search: SpecSearch):
    """Within the block, ``search`` is the current search (and what :func:`resolve_domains` extends); on
    leaving it, the one before it is again."""
    token = _CURRENT.set(search)
    try:
        yield search
    finally:
        _CURRENT.reset(token)


def adopt_search(search: SpecSearch) -> None:
    """Make ``search`` the current search for the rest of this context (a worker process's start, given
    its parent's)."""
    _CURRENT.set(search)


def spec_dirs() -> list[Path]:
    """Folders searched for domain specs (the current search's, :meth:`SpecSearch.folders`)."""
    return current_search().folders()


def spec_files(directory: Path | None = None) -> dict[str, Path]:
    """Domain id -> spec file: every ``*.yaml`` that declares a domain in the current search (or in
    ``directory`` alone), with the spec files given on the command line. An id declared twice is an error."""
    if directory is not None:
        return _by_domain(_folder_specs([directory]))
    return current_search().spec_files()


def is_spec_path(token: str) -> bool:
    return token.endswith((".yaml", ".yml")) or "/" in token or os.sep in token


def resolve_domains(text, option: str = "--domains") -> list[str]:
    """``A,B,path/to/c.yaml`` (or a list of such tokens) -> domain ids, in order. A spec file is validated like
    a shipped spec and added to the current search (:func:`current_search`) for the rest of its block (a
    command's :func:`using_specs` block): its domain is then looked up by id like any other."""
    tokens = [t.strip() for t in (text.split(",") if isinstance(text, str) else text) if str(t).strip()]
    search, names = current_search().resolve(tokens, option)
    _CURRENT.set(search)
    return names


def resolve_domain(token: str, option: str = "--domains") -> str:
    """A domain id, or the path of a spec file (see :func:`resolve_domains`): its domain id."""
    return resolve_domains([token], option)[0]


def spec_digest(domain: str | DomainSpec) -> dict:
    """What a dataset records of the spec it was made from (a domain of the current search, or a spec read
    from a file): its file, content hash and parsed fields."""
    path = Path(domain.path) if isinstance(domain, DomainSpec) else spec_files()[domain]
    raw = Path(path).read_bytes()
    return {"file": str(path), "sha256": hashlib.sha256(raw).hexdigest(), "fields": yaml.safe_load(raw)}


def changed_fields(old, new, prefix: str = "") -> list[str]:
    """Dotted names of the fields that differ between two parsed specs."""
    if isinstance(old, dict) and isinstance(new, dict):
        return [c for k in sorted(set(old) | set(new), key=str)
                for c in changed_fields(old.get(k), new.get(k), f"{prefix}{k}.")]
    return [] if old == new else [prefix.rstrip(".")]


def get_spec(domain: str) -> DomainSpec:
    """The parsed, checked spec of a domain in the current search (:func:`current_search`; cached per version
    of its file: the same object while the file is unchanged; ``get_spec.cache_clear()`` forgets them).

    Args:
        domain: A domain id with a spec file (``Home``, ``SmallOffice``, ... ; ``edd-sim domains``
            lists them, with the folders of ``--specs`` / ``EDD_SIM_SCENES`` included).

    Returns:
        The frozen :class:`DomainSpec` the sampler draws scenes from.

    Raises:
        SpecError: An unknown domain, or a spec file that does not parse (the message names the
            file and field).
    """
    return current_search().get(domain)


get_spec.cache_clear = _parsed.cache_clear


def load_sequences(path: Path | None = None) -> dict[str, tuple[str, ...]]:
    """Named domain orders from ``scenes/sequences.yaml``; every domain must have a spec."""
    path = path or scenes_dir() / "sequences.yaml"
    data = read_yaml(path)
    known = spec_files(path.parent)
    reader = SpecReader(str(path), data)
    orders = {}
    for name, domains in reader.get("orders").items():
        if not isinstance(domains, list) or not domains:
            reader.fail(f"orders.{name}", "expected a non-empty list of domain ids")
        missing = [d for d in domains if d not in known]
        if missing:
            reader.fail(f"orders.{name}", f"unknown domains {missing}; known: {', '.join(known)}")
        orders[name] = tuple(domains)
    return orders


@lru_cache(maxsize=None)
def load_palettes() -> dict[str, tuple[tuple[float, float, float], ...]]:
    """Named colour palettes (sRGB 0-1) from ``assets/palettes.yaml``."""
    path = assets_dir() / "palettes.yaml"
    data = read_yaml(path)
    palettes = {}
    for name, colours in data.items():
        parsed = []
        for colour in colours:
            text = str(colour).lstrip("#")
            if not re.fullmatch(r"[0-9a-fA-F]{6}", text):
                raise SpecError(f"{path}: field '{name}': expected '#rrggbb' colours, got {colour!r}")
            parsed.append(tuple(int(text[i : i + 2], 16) / 255 for i in (0, 2, 4)))
        palettes[name] = tuple(parsed)
    return palettes
