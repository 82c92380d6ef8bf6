"""Rendered shifts: named, seeded changes to a domain's scenes, declared in ``scenes/shifts.yaml``.

A :class:`Shift` has a kind and the kind's parameters; each parameter's value is the
change at severity 5 and severity ``s`` applies ``s/5`` of it (factors are applied as
``factor ** (s/5)``). Severity 0 is the unshifted scene. Kinds without a severity
(``embodiment``, ``domain``) take severity 0 or 1.

Where a shift acts:

* **spec-level** kinds edit the :class:`~edd_sim.scene.spec.DomainSpec` before sampling, so the
  sampler places things consistently (collision-free, seats, the robot near people):
  ``clutter`` (furniture counts), ``crowding`` (population), ``placement`` (the robot's
  placement mix and distance) and ``domain`` (another domain's spec). Sampling stages are
  independent (:func:`edd_sim.scene.sampling.stage_rng`), so a crowding shift keeps the room,
  camera, furniture and lighting of the unshifted scene and changes only who is there;
  a clutter shift keeps the room, camera and lighting; a placement shift changes only the
  robot.
* **config-level** kinds edit the sampled :class:`~edd_sim.scene.scene_config.SceneConfig` and
  change exactly what they name: ``lighting`` only ``config.lighting``; ``camera`` only
  ``config.camera``; ``appearance`` only the people's ``top``/``bottom``/``height``;
  ``embodiment`` only the robot's ``model`` and ``height``; ``palette`` only the room's
  colours/floor material and the furniture's main colours.

Random choices of a shift (the direction a camera moves, the colours picked from a
palette) come from ``stage_rng(scene seed, "shift:<name>")``: the same scene seed, shift
and severity give the same scene.

Labels: a shifted scene is scored with the norm model of the spec it was sampled from
(:func:`shifted_scene` returns it): the shifted spec for spec-level kinds (its norms are the
domain's own), the new domain's spec for ``domain`` shifts, the domain's spec otherwise.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, field
from functools import lru_cache, partial
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from edd_sim.errors import unknown
from edd_sim.scene.scene_config import Camera, Furniture, Lighting, SceneConfig
from edd_sim.scene.spec import (FLOOR_MATERIALS, ROBOT_PLACEMENTS, DomainSpec, SpecError, SpecReader, get_spec, load_palettes,
                   read_yaml, spec_files)

MAX_SEVERITY = 5
SHIFT_NAME = re.compile(r"^[a-z][a-z0-9]*(-[a-z0-9]+)*$")
SPEC_KINDS = ("clutter", "crowding", "placement", "domain")
CONFIG_KINDS = ("lighting", "camera", "appearance", "embodiment", "palette")
RENDER_KINDS = ("style",)  # the same scenes drawn another way (edd_sim.scene.surfaces.STYLES)
KINDS = CONFIG_KINDS + SPEC_KINDS + RENDER_KINDS
NO_SEVERITY = ("embodiment", "domain", "style")
RESAMPLE_ATTEMPTS = 10
HUMANS = ("adult", "child")

# kind -> parameter -> (type, lo, hi); types: number, int, palette, material, model, domain, placement, kinds
PARAMETERS: dict[str, dict[str, tuple[str, float, float]]] = {
    "lighting": {"brightness": ("number", 0.02, 20), "color_temperature": ("number", 1500, 12000),
                 "azimuth": ("number", -360, 360), "elevation": ("number", -85, 85)},
    "camera": {"height": ("number", -3, 3), "pitch": ("number", -60, 60), "fovy": ("number", -80, 80),
               "position": ("number", 0, 10)},
    "clutter": {"furniture": ("number", 0, 6), "kinds": ("kinds", 0, 0)},
    "crowding": {"adults": ("int", -30, 30), "children": ("int", -10, 10), "dogs": ("int", -5, 5),
                 "cats": ("int", -5, 5), "group_prob": ("number", -1, 1), "group_size": ("int", -6, 6)},
    "placement": {"placement": ("placement", 0, 1), "distance": ("number", 0.1, 10)},
    "appearance": {"clothes_palette": ("palette", 0, 0), "trousers_palette": ("palette", 0, 0),
                   "height": ("number", -0.6, 0.6)},
    "embodiment": {"model": ("model", 0, 0)},
    "palette": {"wall_palette": ("palette", 0, 0), "floor_palette": ("palette", 0, 0),
                "furniture_palette": ("palette", 0, 0), "floor_material": ("material", 0, 0)},
    "domain": {"domain": ("domain", 0, 0)},
    "style": {"style": ("style", 0, 0)},
}
# Limits the shifted specs keep to (the spec validator's ranges).
_COUNT_MAX = {"adults": 30, "children": 10, "dogs": 5, "cats": 5}
_WALL_ITEMS = ("door", "window")  # keep their colours under a furniture palette shift


class ShiftError(SpecError):
    """A malformed shift or a bad severity: the message names the file, the field and what is allowed."""


@dataclass(frozen=True)
class Shift:
    name: str
    kind: str  # one of KINDS
    params: dict[str, Any] = field(default_factory=dict)  # value at severity 5
    description: str = ""
    severities: tuple[int, ...] = (1, 2, 3, 4, 5)  # the levels a probe renders
    path: str = ""

    @property
    def has_severity(self) -> bool:
        return self.kind not in NO_SEVERITY

    @property
    def level(self) -> str:
        """Where the shift acts: ``spec`` (before sampling), ``config`` (after) or ``render`` (how it is drawn)."""
        return "spec" if self.kind in SPEC_KINDS else ("render" if self.kind in RENDER_KINDS else "config")

    def check_severity(self, severity: int) -> int:
        allowed = range(0, MAX_SEVERITY + 1) if self.has_severity else range(0, 2)
        if isinstance(severity, bool) or int(severity) != severity or severity not in allowed:
            raise ShiftError(f"shift {self.name!r} ({self.kind}): severity {severity!r} is not allowed; "
                             f"allowed: {', '.join(map(str, allowed))}")
        return int(severity)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "kind": self.kind, "params": dict(self.params), "description": self.description,
                "severities": list(self.severities)}


# ---------------------------------------------------------------- loading
def default_shifts_path() -> Path:
    from edd_sim.resources import scenes_dir

    return scenes_dir() / "shifts.yaml"


def parse_shifts(data: Any, path: str) -> dict[str, Shift]:
    """Validate the parsed YAML of a shifts file; errors name the file, field and allowed values."""
    top = SpecReader(path, data)
    top.check_keys(("shifts",))
    entries = top.get("shifts")
    if not isinstance(entries, dict) or not entries:
        top.fail("shifts", "expected a mapping from shift name to shift")
    palettes, domains = set(load_palettes()), set(spec_files())
    from edd_sim.scene.assets import ROBOT_MODELS, furniture_recipes

    shifts = {}
    for name, entry in entries.items():
        if not isinstance(name, str) or not SHIFT_NAME.match(name):
            top.fail(f"shifts.{name}", "a shift name is lower-case words joined by '-' (e.g. camera-low)")
        r = top.child("shifts").child(name)
        kind = r.text("kind", choices=KINDS)
        allowed = PARAMETERS[kind]
        r.check_keys(("kind", "description", "severities", *allowed))
        params: dict[str, Any] = {}
        for key, (typ, lo, hi) in allowed.items():
            if key not in r.data:
                continue
            if typ == "number":
                params[key] = r.number(key, lo=lo, hi=hi)
            elif typ == "int":
                value = r.number(key, lo=lo, hi=hi)
                if not value.is_integer():
                    r.fail(key, f"expected an integer in [{lo:g}, {hi:g}], got {r.data[key]!r}")
                params[key] = int(value)
            elif typ == "palette":
                value = r.text(key)
                if value not in palettes:
                    r.fail(key, f"unknown palette {value!r}; defined in assets/palettes.yaml: {', '.join(sorted(palettes))}")
                params[key] = value
            elif typ == "material":
                params[key] = r.text(key, choices=FLOOR_MATERIALS)
            elif typ == "model":
                params[key] = r.text(key, choices=tuple(ROBOT_MODELS))
            elif typ == "style":
                from edd_sim.scene.surfaces import STYLES

                params[key] = r.text(key, choices=STYLES)
            elif typ == "domain":
                params[key] = r.text(key, choices=tuple(sorted(domains)))
            elif typ == "kinds":
                value = r.get(key)
                known = set(furniture_recipes())
                if not isinstance(value, list) or not value or any(v not in known for v in value):
                    r.fail(key, f"expected a list of furniture kinds; allowed: {', '.join(sorted(known))}")
                params[key] = tuple(value)
            elif typ == "placement":
                p = r.child(key)
                p.check_keys(ROBOT_PLACEMENTS)
                mix = {k: p.number(k, default=0.0, lo=0, hi=1) for k in ROBOT_PLACEMENTS}
                if abs(sum(mix.values()) - 1) > 1e-6:
                    r.fail(key, f"probabilities must sum to 1, got {sum(mix.values()):g}")
                params[key] = mix
        if not params or (kind == "clutter" and "furniture" not in params):
            needed = "furniture" if kind == "clutter" else f"one of {', '.join(allowed)}"
            r.fail("", f"a {kind} shift needs {needed}")
        levels = tuple(range(1, MAX_SEVERITY + 1)) if kind not in NO_SEVERITY else (1,)
        severities = r.get("severities", list(levels))
        if (not isinstance(severities, list) or not severities
                or any(isinstance(s, bool) or s not in levels for s in severities)):
            r.fail("severities", f"expected a list of severities from {', '.join(map(str, levels))}, got {severities!r}")
        shifts[name] = Shift(name, kind, params, r.text("description", ""), tuple(int(s) for s in severities), path)
    return shifts


def load_shifts(path: str | Path | None = None) -> dict[str, Shift]:
    """Shift name -> :class:`Shift` from ``path`` (default ``scenes/shifts.yaml``)."""
    if path is None:
        return dict(_default_shifts())
    return _load(Path(path))


@lru_cache(maxsize=1)
def _default_shifts() -> dict[str, Shift]:
    return _load(default_shifts_path())


def _load(path: Path) -> dict[str, Shift]:
    data = read_yaml(path, ShiftError)
    try:
        return parse_shifts(data, str(path))
    except ShiftError:
        raise
    except SpecError as exc:
        raise ShiftError(str(exc)) from None


def list_shifts(path: str | Path | None = None) -> list[Shift]:
    """Every declared shift, in file order."""
    return list(load_shifts(path).values())


def get_shift(shift: str | Shift) -> Shift:
    """The shift declared as ``shift`` in ``scenes/shifts.yaml`` (a :class:`Shift` is returned as it is).

    Shifts are data, not code: they are declared in that file rather than registered, so this is their
    ``get``; :func:`list_shifts` their ``names``."""
    if isinstance(shift, Shift):
        return shift
    shifts = load_shifts()
    if shift not in shifts:
        raise ShiftError(unknown("shift", shift, allowed=shifts, hint=f"declared in {default_shifts_path()}"))
    return shifts[shift]


# ---------------------------------------------------------------- helpers
def _fraction(shift: Shift, severity: int) -> float:
    return shift.check_severity(severity) / MAX_SEVERITY


def _blend(a, b, t: float) -> tuple[float, float, float]:
    return tuple(round((1 - t) * float(x) + t * float(y), 4) for x, y in zip(a, b))


def _pick(rng: np.random.Generator, palette: str):
    colours = load_palettes()[palette]
    return colours[int(rng.integers(len(colours)))]


def shift_rng(seed: int, shift: Shift) -> np.random.Generator:
    from edd_sim.scene.sampling import stage_rng

    return stage_rng(seed, f"shift:{shift.name}")


# ---------------------------------------------------------------- spec-level
def shift_spec(spec: DomainSpec, shift: str | Shift, severity: int) -> DomainSpec:
    """The DomainSpec a spec-level shift samples from (``spec`` itself for config-level kinds)."""
    shift = get_shift(shift)
    t = _fraction(shift, severity)
    if t == 0 or shift.level != "spec":
        return spec
    p = shift.params
    if shift.kind == "domain":
        return get_spec(p["domain"])
    if shift.kind == "clutter":
        factor = 1 + (p["furniture"] - 1) * t
        kinds = p.get("kinds")

        def scaled(n: int) -> int:
            return int(min(60, math.floor(n * factor + 0.5)))

        rules = tuple(dataclasses.replace(rule, count=(scaled(rule.count[0]), scaled(rule.count[1])))
                      if kinds is None or rule.kind in kinds else rule for rule in spec.furniture)
        return dataclasses.replace(spec, furniture=rules)
    if shift.kind == "crowding":
        pop = spec.population
        changes: dict[str, Any] = {}
        for key, top in _COUNT_MAX.items():
            if key in p:
                add = int(math.floor(p[key] * t + 0.5)) if p[key] >= 0 else -int(math.floor(-p[key] * t + 0.5))
                lo, hi = getattr(pop, key)
                changes[key] = (int(np.clip(lo + add, 0, top)), int(np.clip(hi + add, 0, top)))
        group = pop.group
        if "group_prob" in p:
            group = dataclasses.replace(group, prob=float(np.clip(group.prob + p["group_prob"] * t, 0, 1)))
        if "group_size" in p:
            add = int(round(p["group_size"] * t))
            group = dataclasses.replace(group, size=tuple(int(np.clip(v + add, 2, 8)) for v in group.size))
        return dataclasses.replace(spec, population=dataclasses.replace(pop, group=group, **changes))
    if shift.kind == "placement":
        robot = spec.robot
        if "placement" in p:
            mix = {k: (1 - t) * robot.placement.get(k, 0.0) + t * p["placement"].get(k, 0.0) for k in ROBOT_PLACEMENTS}
            total = sum(mix.values())
            robot = dataclasses.replace(robot, placement={k: v / total for k, v in mix.items()})
        if "distance" in p:
            factor = p["distance"] ** t
            robot = dataclasses.replace(robot, distance=tuple(float(np.clip(v * factor, 0.3, 20)) for v in robot.distance))
        return dataclasses.replace(spec, robot=robot)
    raise AssertionError(shift.kind)


# ---------------------------------------------------------------- config-level
def _shift_lighting(lighting: Lighting, p: dict, t: float) -> Lighting:
    from edd_sim.scene.render import kelvin_to_rgb

    gain = np.ones(3) * (p.get("brightness", 1.0) ** t)
    if "color_temperature" in p:
        gain *= (1 - t) + t * np.array(kelvin_to_rgb(p["color_temperature"]))

    def scale(colour) -> tuple[float, float, float]:
        return tuple(round(float(c * g), 4) for c, g in zip(colour, gain))

    lights = []
    for light in lighting.lights:
        changes: dict[str, Any] = {"color": scale(light.color)}
        if light.kind == "directional" and ("azimuth" in p or "elevation" in p):
            dx, dy, dz = light.direction
            norm = math.sqrt(dx * dx + dy * dy + dz * dz) or 1.0
            azimuth = math.atan2(-dy, -dx) + math.radians(p.get("azimuth", 0.0) * t)  # where the sun is
            elevation = math.asin(float(np.clip(-dz / norm, -1, 1))) + math.radians(p.get("elevation", 0.0) * t)
            elevation = float(np.clip(elevation, math.radians(5), math.radians(89)))
            changes["direction"] = tuple(round(v, 4) for v in (
                -math.cos(elevation) * math.cos(azimuth), -math.cos(elevation) * math.sin(azimuth), -math.sin(elevation)))
        lights.append(dataclasses.replace(light, **changes))
    return Lighting(scale(lighting.ambient), tuple(lights))


def _shift_camera(config: SceneConfig, p: dict, t: float, rng: np.random.Generator) -> Camera:
    cam, room = config.camera, config.room
    pos, look = np.array(cam.position, float), np.array(cam.look_at, float)
    forward = look - pos
    if "pitch" in p:
        length = float(np.linalg.norm(forward))
        heading = math.atan2(forward[1], forward[0])
        pitch = math.asin(float(np.clip(-forward[2] / length, -1, 1))) + math.radians(p["pitch"] * t)
        pitch = float(np.clip(pitch, math.radians(-30), math.radians(89)))
        forward = length * np.array([math.cos(heading) * math.cos(pitch), math.sin(heading) * math.cos(pitch), -math.sin(pitch)])
    new = pos.copy()
    if "position" in p:
        angle = rng.uniform(0, 2 * math.pi)
        new[:2] += p["position"] * t * np.array([math.cos(angle), math.sin(angle)])
        new[0], new[1] = np.clip(new[0], 0.1, room.width - 0.1), np.clip(new[1], 0.1, room.depth - 0.1)
    if "height" in p:
        new[2] = np.clip(new[2] + p["height"] * t, 0.3, room.height - 0.05)
    fovy = float(np.clip(cam.fovy + p.get("fovy", 0.0) * t, 15, 120)) if "fovy" in p else cam.fovy
    return Camera(position=tuple(round(float(v), 4) for v in new),
                  look_at=tuple(round(float(v), 4) for v in new + forward), fovy=round(fovy, 2))


def shift_config(config: SceneConfig, shift: str | Shift, *, severity: int, seed: int | None = None) -> SceneConfig:
    """``config`` with a config-level shift applied (unchanged for spec-level kinds).

    ``seed`` (default ``config.seed``) seeds the shift's random choices."""
    shift = get_shift(shift)
    t = _fraction(shift, severity)
    if t == 0 or shift.level != "config":
        return config
    p = shift.params
    rng = shift_rng(config.seed if seed is None else seed, shift)
    if shift.kind == "lighting":
        return config.replace(lighting=_shift_lighting(config.lighting, p, t))
    if shift.kind == "camera":
        return config.replace(camera=_shift_camera(config, p, t, rng))
    if shift.kind == "embodiment":
        from edd_sim.scene.sampling import ROBOT_HEIGHT

        robot = dataclasses.replace(config.robot, model=p["model"], height=ROBOT_HEIGHT.get(p["model"], config.robot.height))
        return config.replace(agents=(robot, *config.agents[1:]))
    if shift.kind == "appearance":
        agents = [config.agents[0]]
        for agent in config.agents[1:]:
            changes: dict[str, Any] = {}
            if agent.kind in HUMANS:  # one draw per palette per person, so results do not depend on other params
                if "clothes_palette" in p:
                    changes["top"] = _blend(agent.top, _pick(rng, p["clothes_palette"]), t)
                if "trousers_palette" in p:
                    changes["bottom"] = _blend(agent.bottom, _pick(rng, p["trousers_palette"]), t)
                if "height" in p:
                    changes["height"] = round(float(np.clip(agent.height + p["height"] * t, 0.7, 2.1)), 3)
            agents.append(dataclasses.replace(agent, **changes))
        return config.replace(agents=tuple(agents))
    if shift.kind == "palette":
        room = config.room
        changes = {}
        if "wall_palette" in p:
            changes["wall_color"] = _blend(room.wall_color, _pick(rng, p["wall_palette"]), t)
        if "floor_palette" in p:
            changes["floor_color"] = _blend(room.floor_color, _pick(rng, p["floor_palette"]), t)
        if "floor_material" in p:
            changes["floor_material"] = p["floor_material"]
        furniture: Sequence[Furniture] = config.furniture
        if "furniture_palette" in p:
            furniture = tuple(item if item.kind in _WALL_ITEMS else
                              dataclasses.replace(item, color=_blend(item.color, _pick(rng, p["furniture_palette"]), t))
                              for item in config.furniture)
        return config.replace(room=dataclasses.replace(room, **changes), furniture=tuple(furniture))
    raise AssertionError(shift.kind)


# ---------------------------------------------------------------- whole scenes
def shifted_scene(spec: DomainSpec | str, seed: int, *, shift: str | Shift,
                  severity: int) -> tuple[SceneConfig, DomainSpec]:
    """(scene, the spec whose norm model labels it) of ``spec`` for ``seed`` under ``shift`` at ``severity``.

    When a shifted spec leaves the robot no place (much clutter or crowding in a small room),
    the scene is drawn again with :func:`derived_seed` (up to ``RESAMPLE_ATTEMPTS`` times);
    ``config.seed`` then names the seed used."""
    from edd_sim.scene.sampling import sample_scene

    from edd_sim.scene.sampling import SamplingError

    spec = get_spec(spec) if isinstance(spec, str) else spec
    shift = get_shift(shift)
    shifted = shift_spec(spec, shift, severity)
    for attempt in range(RESAMPLE_ATTEMPTS + 1):
        try:
            config = sample_scene(shifted, seed if attempt == 0 else derived_seed(seed, f"shift:{shift.name}", attempt))
            break
        except SamplingError:
            if shifted is spec or attempt == RESAMPLE_ATTEMPTS:  # unshifted specs fail as generate would
                raise
    return shift_config(config, shift, severity=severity, seed=seed), shifted


def derived_seed(seed: int, purpose: str, k: int) -> int:
    """The ``k``-th replacement seed of ``seed`` for ``purpose`` (a scene that could not be sampled)."""
    import zlib

    return int(np.random.SeedSequence([int(seed), zlib.crc32(purpose.encode()), int(k)]).generate_state(1)[0])


def apply_shift(spec: DomainSpec | str, seed: int, *, shift: str | Shift, severity: int) -> SceneConfig:
    """The scene of ``spec`` for ``seed`` with ``shift`` at ``severity`` (0 = :func:`sample_scene`)."""
    return shifted_scene(spec, seed, shift=shift, severity=severity)[0]


def _job_scene(domain: str, index: int, seed: int, shift: Shift, severity: int, specs: dict[str, DomainSpec]):
    """:func:`edd_sim.data.generate.generate`'s ``scene_fn`` for a shifted dataset (module level: picklable); the
    domains' ``specs`` come with it, resolved by the process that made the jobs."""
    return shifted_scene(specs[domain], seed, shift=shift, severity=severity)


def shifted_domains(domains: Sequence[str], shift: str | Shift, severity: int) -> list[str]:
    """The domains a shifted set holds: a ``domain`` shift replaces them all by its domain."""
    shift = get_shift(shift)
    if shift.kind == "domain" and shift.check_severity(severity) > 0:
        return [shift.params["domain"]]
    return list(domains)


def render_shifted(domains: Sequence[str], shift: str | Shift, *, severity: int, n: int, seed: int, out: str | Path,
                   width: int = 256, height: int = 144, workers: int = 1, robot: str = "Pepper",
                   progress: bool = True) -> Path:
    """Render ``n`` shifted scenes per domain in the datasets' layout; returns the collection folder.

    Scene ``i`` of a domain uses the seed :func:`edd_sim.data.generate.generate` gives it, so
    ``OUT/.../<Domain>_<i>`` pairs with the same image of an unshifted set made with the
    same seed (and, but for the shift, has the same simulated raters). A ``domain`` shift
    renders ``n`` scenes of its domain instead; a ``style`` shift renders the unshifted scenes in its style
    (same SceneConfigs, masks and labels: what changes is only how the frames look). The shift is recorded in
    ``<collection>/shift.json``; resuming a folder made with another shift is an error.
    """
    from edd_sim.data.generate import COLLECTION, generate
    from edd_sim.io import write_json

    shift = get_shift(shift)
    severity = shift.check_severity(severity)
    record = {"shift": shift.name, "kind": shift.kind, "severity": severity, "params": _plain(shift.params),
              "domains": list(domains)}
    marker = Path(out) / COLLECTION / "shift.json"
    if marker.exists():
        import json

        previous = json.loads(marker.read_text())
        if previous != record:
            raise ShiftError(f"{marker}: this folder holds shift {previous.get('shift')!r} at severity "
                             f"{previous.get('severity')!r} of {previous.get('domains')}; use another folder for "
                             f"{shift.name!r} at {severity} of {list(domains)}")
    elif (marker.parent / "manifest.json").exists():
        raise ShiftError(f"{marker.parent}: holds an unshifted dataset; use another folder for shift {shift.name!r}")
    target = shifted_domains(domains, shift, severity)
    specs = {domain: get_spec(domain) for domain in target}  # bad domains fail before the marker is written
    scene_fn = None if severity == 0 or shift.level in ("render",) or shift.kind == "domain" else \
        partial(_job_scene, shift=shift, severity=severity, specs=specs)
    style = shift.params["style"] if shift.level == "render" and severity > 0 else None
    write_json(marker, record)  # first, so that a half-rendered folder already says what it holds
    return generate(target, n, seed=seed, out=Path(out), width=width, height=height, workers=workers, robot=robot,
                    progress=progress, scene_fn=scene_fn,
                    **({"style": style} if style else {}))


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    return value


__all__ = [
    "CONFIG_KINDS", "KINDS", "SPEC_KINDS", "Shift", "ShiftError", "apply_shift", "get_shift", "list_shifts",
    "load_shifts", "parse_shifts", "render_shifted", "shift_config", "shift_spec", "shifted_domains", "shifted_scene",
    "shifts_command",
]


def shifts_command() -> None:
    """List the rendered shifts of scenes/shifts.yaml: kind, what it edits, severities, parameters."""
    import typer

    try:
        shifts = list_shifts()
    except SpecError as exc:
        typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
        raise typer.Exit(2)
    for s in shifts:
        params = ", ".join(f"{k}={v}" for k, v in _plain(s.params).items())
        levels = ",".join(map(str, s.severities)) if s.has_severity else "-"
        typer.echo(f"{s.name:18} {s.kind:10} {s.level:6} severities {levels:9} {params}")
        if s.description:
            typer.echo(f"{'':18} {s.description}")
    typer.echo(f"({len(shifts)} shifts in {default_shifts_path()})")
