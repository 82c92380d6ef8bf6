"""Domain specs: one YAML file per domain under ``scenes/``, validated on load.

A spec declares what a domain's rooms look like and who is in them; the sampler
(:mod:`edd_sim.scene.sampling`) turns a spec and a seed into a SceneConfig. Every error
names the file, the field and what is allowed.
"""

from __future__ import annotations

import hashlib
import os
import re
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import yaml

from edd_sim.constants import ACTIONS, MANNERSDB_FEATURES
from edd_sim.resources import assets_dir, scenes_dir
from edd_sim.errors import EddSimError
from edd_sim.scene.scene_config import Look

PLACEMENTS = ("wall", "corner", "center", "anywhere", "cluster", "front", "around", "row", "floor")
FLOOR_MATERIALS = ("wood", "carpet", "tiles", "concrete")
DOMAIN_ID = re.compile(r"^[A-Z][A-Za-z0-9]*(-[A-Za-z0-9]+)*$")
# Extra scene terms the norm modifiers may read besides the MannersDB features.
SCENE_TERMS = ("seated people", "people per 10 m2", "people near robot", "meeting")


class SpecError(EddSimError):
    """A malformed spec: the message names the file, the field and what is allowed."""


Range = tuple[float, float]


@dataclass(frozen=True)
class FurnitureRule:
    kind: str
    count: tuple[int, int]
    place: str  # one of PLACEMENTS
    target: str = ""  # for front/around: the furniture kind they attach to
    size: tuple[Range, Range, Range] | None = None  # overrides the recipe's size ranges
    palette: str = ""  # palette name; empty uses the recipe's default
    seats: int = 0  # number of people who can sit on one item


@dataclass(frozen=True)
class GroupRule:
    prob: float
    size: tuple[int, int]
    radius: Range
    formation: tuple[str, ...] = ("circle",)


@dataclass(frozen=True)
class Population:
    adults: tuple[int, int]
    children: tuple[int, int]
    dogs: tuple[int, int]
    cats: tuple[int, int]
    group: GroupRule
    seated: float  # probability that a non-group adult sits when a seat is free
    height_adult: Range = (1.55, 1.95)
    height_child: Range = (0.95, 1.35)
    clothes_palette: str = "clothes_casual"


@dataclass(frozen=True)
class RobotRule:
    model: str
    # Probabilities of where the robot stands relative to the people (sum to 1).
    placement: dict[str, float]
    distance: Range  # distance to the target person / group rim for near placements


@dataclass(frozen=True)
class CameraRule:
    height: Range
    fovy: Range
    pitch: Range  # degrees below horizontal
    jitter: float  # metres of position jitter
    mount: str = "corner"  # corner | end (a corridor's far end)


@dataclass(frozen=True)
class LightingRule:
    ambient: Range
    sun: Range  # directional light strength
    color_temperature: Range  # kelvin
    lamps: tuple[int, int]  # point lights under the ceiling


@dataclass(frozen=True)
class NormTerm:
    action: str
    feature: str  # a MannersDB raw feature name or one of SCENE_TERMS
    coef: float  # added per unit of the feature (binary features: when true)


@dataclass(frozen=True)
class Norms:
    offsets: dict[str, float] = field(default_factory=dict)
    terms: tuple[NormTerm, ...] = ()


@dataclass(frozen=True)
class RoomRule:
    width: Range
    depth: Range
    height: Range
    wall_palette: str
    floor_palette: str
    floor_material: str
    doors: tuple[int, int]
    windows: tuple[int, int]


@dataclass(frozen=True)
class DomainSpec:
    domain: str
    description: str
    style: str  # home | office
    room: RoomRule
    furniture: tuple[FurnitureRule, ...]
    population: Population
    robot: RobotRule
    music: float
    camera: CameraRule
    lighting: LightingRule
    norms: Norms
    path: str = ""
    look: Look = Look()  # the camera look its scenes are drawn with (parse_look)


ROBOT_PLACEMENTS = ("near_human", "in_group", "facing_group", "behind_human", "free")


# ---------------------------------------------------------------- validation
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

    def number(self, name: str, default: Any = ..., lo: float = -1e9, hi: float = 1e9) -> float:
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

    def span(self, name: str, default: Any = ..., lo: float = -1e9, hi: float = 1e9, integer: bool = False) -> tuple:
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


# The knobs of a spec's ``look:`` and their allowed ranges (docs/scenes.md, docs/look.md).
LOOK_RANGES: dict[str, tuple[float, float]] = {
    "exposure": (-2.0, 2.0),  # stops, added to the renderer's (--exposure)
    "white_balance": (2500.0, 10000.0),  # kelvin drawn as white
    "contrast": (0.5, 2.0),  # slope of the tone curve around mid grey
}


def parse_look(raw: Any, path: str) -> Look:
    """The spec's ``look:`` mapping as a :class:`Look` (an empty mapping: the default look); a knob outside
    :data:`LOOK_RANGES`, an unknown knob or a non-mapping is a SpecError naming ``path`` and the field."""
    reader = SpecReader(path, raw, "look.")
    reader.check_keys(tuple(LOOK_RANGES))
    default = Look()
    return Look(**{name: reader.number(name, getattr(default, name), lo, hi) for name, (lo, hi) in LOOK_RANGES.items()})


def _palette_names() -> set[str]:
    return set(load_palettes())


def _recipe_kinds() -> set[str]:
    from edd_sim.scene.assets import furniture_recipes

    return set(furniture_recipes())


def _feature_names() -> set[str]:
    return set(MANNERSDB_FEATURES) | set(SCENE_TERMS)


def parse_spec(data: Any, path: str) -> DomainSpec:
    top = SpecReader(path, data)
    top.check_keys(("domain", "description", "style", "room", "furniture", "population", "robot", "music",
                    "camera", "lighting", "norms", "look"))
    domain = top.text("domain")
    if not DOMAIN_ID.match(domain):
        top.fail("domain", f"{domain!r} is not a domain id: CamelCase words joined by '-', no '_' or spaces")
    palettes = _palette_names()

    def palette(reader: SpecReader, name: str, default: Any = ...) -> str:
        value = reader.text(name, default)
        if value and value not in palettes:
            reader.fail(name, f"unknown palette {value!r}; defined in assets/palettes.yaml: {', '.join(sorted(palettes))}")
        return value

    r = top.child("room")
    r.check_keys(("width", "depth", "height", "wall_palette", "floor_palette", "floor_material", "doors", "windows"))
    room = RoomRule(
        width=r.span("width", lo=1.5, hi=60), depth=r.span("depth", lo=1.5, hi=60), height=r.span("height", lo=2, hi=8),
        wall_palette=palette(r, "wall_palette"), floor_palette=palette(r, "floor_palette"),
        floor_material=r.text("floor_material", "wood", FLOOR_MATERIALS),
        doors=r.span("doors", [1, 1], 0, 6, True), windows=r.span("windows", [0, 2], 0, 8, True),
    )

    kinds = _recipe_kinds()
    items = top.get("furniture")
    if not isinstance(items, list):
        top.fail("furniture", "expected a list of furniture rules")
    furniture = []
    for i, item in enumerate(items):
        f = SpecReader(path, item, f"furniture[{i}].")
        f.check_keys(("kind", "count", "place", "target", "size", "palette", "seats"))
        kind = f.text("kind")
        if kind not in kinds:
            f.fail("kind", f"unknown furniture kind {kind!r}; allowed: {', '.join(sorted(kinds))}")
        place = f.text("place", "anywhere", PLACEMENTS)
        target = f.text("target", "")
        if place in ("front", "around") and target not in {rule.kind for rule in furniture}:
            f.fail("target", f"placement {place!r} needs the kind of an earlier furniture rule, got {target!r}")
        size = None
        if "size" in item:
            s = f.child("size")
            s.check_keys(("length", "depth", "height"))
            size = (s.span("length", lo=0.05, hi=20), s.span("depth", lo=0.05, hi=20), s.span("height", lo=0.005, hi=4))
        furniture.append(FurnitureRule(kind, f.span("count", lo=0, hi=60, integer=True), place, target, size,
                                       palette(f, "palette", ""), int(f.number("seats", 0, 0, 12))))

    p = top.child("population")
    p.check_keys(("adults", "children", "dogs", "cats", "group", "seated", "height_adult", "height_child",
                  "clothes_palette"))
    g = p.child("group", {"prob": 0.0, "size": [3, 3], "radius": [0.5, 1.0]})
    g.check_keys(("prob", "size", "radius", "formation"))
    formation = g.get("formation", ["circle"])
    if not isinstance(formation, list) or not formation or any(v not in ("circle", "semicircle") for v in formation):
        g.fail("formation", f"expected a list of circle/semicircle, got {formation!r}")
    population = Population(
        adults=p.span("adults", lo=0, hi=30, integer=True), children=p.span("children", [0, 0], 0, 10, True),
        dogs=p.span("dogs", [0, 0], 0, 5, True), cats=p.span("cats", [0, 0], 0, 5, True),
        group=GroupRule(g.number("prob", lo=0, hi=1), g.span("size", lo=2, hi=8, integer=True),
                        g.span("radius", lo=0.3, hi=2.5), tuple(formation)),
        seated=p.number("seated", 0.0, 0, 1),
        height_adult=p.span("height_adult", [1.55, 1.95], 1.3, 2.1), height_child=p.span("height_child", [0.95, 1.35], 0.7, 1.5),
        clothes_palette=palette(p, "clothes_palette", "clothes_casual"),
    )

    b = top.child("robot")
    b.check_keys(("model", "placement", "distance"))
    from edd_sim.scene.assets import ROBOT_MODELS

    pl = b.child("placement")
    pl.check_keys(ROBOT_PLACEMENTS)
    placement = {k: pl.number(k, 0.0, 0, 1) for k in ROBOT_PLACEMENTS}
    if abs(sum(placement.values()) - 1) > 1e-6:
        b.fail("placement", f"probabilities must sum to 1, got {sum(placement.values()):g}")
    robot = RobotRule(b.text("model", "pepper", tuple(ROBOT_MODELS)), placement, b.span("distance", lo=0.3, hi=20))

    c = top.child("camera")
    c.check_keys(("height", "fovy", "pitch", "jitter", "mount"))
    camera = CameraRule(c.span("height", lo=1.0, hi=8), c.span("fovy", lo=20, hi=120), c.span("pitch", lo=0, hi=89),
                        c.number("jitter", 0.0, 0, 2), c.text("mount", "corner", ("corner", "end")))

    li = top.child("lighting")
    li.check_keys(("ambient", "sun", "color_temperature", "lamps"))
    lighting = LightingRule(li.span("ambient", lo=0, hi=2), li.span("sun", lo=0, hi=10),
                            li.span("color_temperature", lo=1500, hi=12000), li.span("lamps", [0, 0], 0, 12, True))

    n = top.child("norms", {})
    n.check_keys(("offsets", "terms"))
    offsets = n.get("offsets", {}) or {}
    if not isinstance(offsets, dict):
        n.fail("offsets", "expected a mapping from action to offset")
    for action, value in offsets.items():
        if action not in ACTIONS:
            n.fail(f"offsets.{action}", f"unknown action; allowed: {', '.join(ACTIONS)}")
        n.child("offsets").number(action, lo=-4, hi=4)
    terms = []
    features = _feature_names()
    for i, item in enumerate(n.get("terms", []) or []):
        t = SpecReader(path, item, f"norms.terms[{i}].")
        t.check_keys(("action", "feature", "coef"))
        action, feature = t.text("action", choices=ACTIONS), t.text("feature")
        if feature not in features:
            t.fail("feature", f"unknown feature {feature!r}; allowed: MannersDB features or {', '.join(SCENE_TERMS)}")
        terms.append(NormTerm(action, feature, t.number("coef", lo=-4, hi=4)))

    return DomainSpec(
        domain=domain, description=top.text("description", ""), style=top.text("style", "office", ("home", "office")),
        room=room, furniture=tuple(furniture), population=population, robot=robot,
        music=top.number("music", 0.0, 0, 1), camera=camera, lighting=lighting,
        norms=Norms({k: float(v) for k, v in offsets.items()}, tuple(terms)), path=path,
        look=parse_look(top.get("look", {}), path),
    )


def read_yaml(path: Path, error: type[Exception] | None = None):
    """The parsed YAML file, or ``error`` (SpecError by default) naming the file."""
    error = error or SpecError
    try:
        return yaml.safe_load(Path(path).read_text())
    except yaml.YAMLError as exc:
        raise error(f"{path}: not valid YAML: {exc}") from None
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror}") from None


def load_spec(path: str | Path) -> DomainSpec:
    return parse_spec(read_yaml(Path(path)), str(path))


# ---------------------------------------------------------------- registry
SPEC_FILES_ENV = "EDD_SIM_SPEC_FILES"  # spec files named on a command line (os.pathsep-separated)


def spec_dirs() -> list[Path]:
    """Folders searched for domain specs: ``EDD_SIM_SCENES`` (os.pathsep-separated; ``--specs`` adds to
    it) first, then the shipped ``scenes/``."""
    extra = [Path(p) for p in os.environ.get("EDD_SIM_SCENES", "").split(os.pathsep) if p]
    shipped = scenes_dir()
    return [*dict.fromkeys(p for p in extra if p.resolve() != shipped.resolve()), shipped]


_DECLARED: dict[tuple, str] = {}  # (path, mtime, size) -> the domain it declares


def _declared_domain(path: Path) -> str:
    """The ``domain`` of a spec file, parsed once per version of the file (a sweep's trials and checks ask
    for every spec's domain each time they load a dataset: two dozen YAML files)."""
    try:
        st = Path(path).stat()
        key = (str(Path(path).resolve()), st.st_mtime_ns, st.st_size)
    except OSError:
        key = None  # read_yaml says what is wrong with it
    if key in _DECLARED:
        return _DECLARED[key]
    data = read_yaml(path) or {}
    domain = data.get("domain") if isinstance(data, dict) else None
    if domain is None:
        raise SpecError(f"{path}: field 'domain': is required")
    if key is not None:
        _DECLARED[key] = domain
    return domain


def spec_files(directory: Path | None = None) -> dict[str, Path]:
    """Domain id -> spec file: every ``*.yaml`` that declares a domain in :func:`spec_dirs` (or in
    ``directory`` alone), plus the spec files given on the command line. An id declared twice is an error."""
    paths = [p for d in ([directory] if directory else spec_dirs()) if d.is_dir() for p in sorted(d.glob("*.yaml"))
             if p.name not in ("sequences.yaml", "shifts.yaml")]
    if directory is None:
        paths += [Path(p) for p in os.environ.get(SPEC_FILES_ENV, "").split(os.pathsep) if p]
    found: dict[str, Path] = {}
    for path in dict.fromkeys(paths):
        domain = _declared_domain(path)
        if domain in found and found[domain].resolve() != path.resolve():
            raise SpecError(f"{path}: field 'domain': {domain!r} is already declared by {found[domain]}; "
                            "give this spec another domain id")
        found.setdefault(domain, path)
    return found


def add_spec_dirs(dirs) -> None:
    """``--specs DIR``: search these folders for specs too (this process and the workers it starts)."""
    for d in dirs:
        if not Path(d).is_dir():
            raise SpecError(f"--specs {d}: not a folder of domain specs")
    current = [p for p in os.environ.get("EDD_SIM_SCENES", "").split(os.pathsep) if p]
    os.environ["EDD_SIM_SCENES"] = os.pathsep.join(dict.fromkeys([*map(str, dirs), *current]))
    get_spec.cache_clear()


def is_spec_path(token: str) -> bool:
    return token.endswith((".yaml", ".yml")) or "/" in token or os.sep in token


def resolve_domain(token: str, option: str = "--domains") -> str:
    """A domain id, or the path of a spec file: the file is validated like a shipped spec, registered for this
    process and the workers it starts, and its domain id returned."""
    token = token.strip()
    if not is_spec_path(token):
        get_spec(token)
        return token
    path = Path(token).expanduser().resolve()
    if not path.is_file():
        raise SpecError(f"{option} {token}: no such spec file")
    spec = load_spec(path)
    files = spec_files()
    if spec.domain in files and files[spec.domain].resolve() != path:
        raise SpecError(f"{path}: field 'domain': {spec.domain!r} is already declared by {files[spec.domain]}; "
                        "give this spec another domain id")
    current = [p for p in os.environ.get(SPEC_FILES_ENV, "").split(os.pathsep) if p]
    os.environ[SPEC_FILES_ENV] = os.pathsep.join(dict.fromkeys([*current, str(path)]))
    get_spec.cache_clear()
    return spec.domain


def resolve_domains(text, option: str = "--domains") -> list[str]:
    """``A,B,path/to/c.yaml`` (or a list of such tokens) -> domain ids, in order."""
    tokens = [t.strip() for t in (text.split(",") if isinstance(text, str) else text) if str(t).strip()]
    return [resolve_domain(t, option) for t in tokens]


def spec_digest(domain: str) -> dict:
    """What a dataset records of the spec it was made from: its file, content hash and parsed fields."""
    path = spec_files()[domain]
    raw = Path(path).read_bytes()
    return {"file": str(path), "sha256": hashlib.sha256(raw).hexdigest(), "fields": yaml.safe_load(raw)}


def changed_fields(old, new, prefix: str = "") -> list[str]:
    """Dotted names of the fields that differ between two parsed specs."""
    if isinstance(old, dict) and isinstance(new, dict):
        return [c for k in sorted(set(old) | set(new), key=str)
                for c in changed_fields(old.get(k), new.get(k), f"{prefix}{k}.")]
    return [] if old == new else [prefix.rstrip(".")]


@lru_cache(maxsize=None)
def get_spec(domain: str) -> DomainSpec:
    """The parsed, checked spec of a domain (cached: the same object for the same name).

    Args:
        domain: A domain id with a spec file (``Home``, ``SmallOffice``, ... ; ``edd-sim domains``
            lists them, with the folders of ``--specs`` / ``EDD_SIM_SCENES`` included).

    Returns:
        The frozen :class:`DomainSpec` the sampler draws scenes from.

    Raises:
        SpecError: An unknown domain, or a spec file that does not parse (the message names the
            file and field).
    """
    files = spec_files()
    if domain not in files:
        where = ", ".join(str(d) for d in spec_dirs())
        raise SpecError(f"unknown domain {domain!r}; known: {', '.join(files)} (one YAML per domain in {where}; "
                        "or give the path of a spec file)")
    return load_spec(files[domain])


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
