"""SceneConfig: a frozen, JSON-serialisable description of one scene.

World frame: right-handed, z up, metres. The floor is the x-y plane and the room
spans ``0 <= x <= room.width``, ``0 <= y <= room.depth``. Headings (``yaw``) are in
degrees, counter-clockwise from +x, so an agent with yaw 90 faces +y.

Rendering a SceneConfig twice gives the same frame; sampling a spec with the same
seed gives the same SceneConfig (see :mod:`edd_sim.scene.sampling`).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Any
from edd_sim.errors import EddSimError

RGB = tuple[float, float, float]


@dataclass(frozen=True)
class Room:
    width: float  # along x
    depth: float  # along y
    height: float
    wall_color: RGB
    floor_color: RGB
    floor_material: str = "wood"  # wood | carpet | tiles | concrete


@dataclass(frozen=True)
class Furniture:
    """Anything that is not a social agent: sofas, desks, doors and windows on walls, ..."""

    kind: str  # a key of the furniture recipes (sofa, desk, chair, door, ...)
    x: float
    y: float
    yaw: float
    size: tuple[float, float, float]  # footprint length (along local x), depth, height
    color: RGB
    accent: RGB = (0.2, 0.2, 0.2)  # second colour (legs, cushions, screen)


@dataclass(frozen=True)
class Agent:
    kind: str  # adult | child | dog | cat | robot
    x: float
    y: float
    yaw: float
    height: float  # standing height in metres (pets: shoulder height)
    posture: str = "standing"  # standing | sitting | lying
    group: int = -1  # index into SceneConfig.groups, -1 when not in a group
    seat: int = -1  # index into SceneConfig.furniture when seated
    seat_height: float = 0.0  # height of the seat surface when seated
    skin: RGB = (0.8, 0.6, 0.5)
    top: RGB = (0.3, 0.3, 0.6)  # shirt / fur / body colour
    bottom: RGB = (0.2, 0.2, 0.25)  # trousers / markings / base colour
    hair: RGB = (0.15, 0.1, 0.05)
    model: str = ""  # robot embodiment (pepper) or empty for non-robots


@dataclass(frozen=True)
class Group:
    """A conversational formation: members stand on a circle and face its centre."""

    cx: float
    cy: float
    radius: float
    formation: str = "circle"  # circle | semicircle


@dataclass(frozen=True)
class Light:
    kind: str  # directional | point
    color: RGB
    direction: tuple[float, float, float] = (0.0, 0.0, -1.0)
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Lighting:
    ambient: RGB
    lights: tuple[Light, ...] = ()


@dataclass(frozen=True)
class Camera:
    position: tuple[float, float, float]
    look_at: tuple[float, float, float]
    fovy: float  # vertical field of view in degrees


@dataclass(frozen=True)
class Look:
    """How the textured look's camera draws a scene (docs/look.md, "A domain's look"): ``exposure`` stops on
    top of the renderer's own exposure, the colour temperature drawn as white (``white_balance``, kelvin) and
    the tone curve's ``contrast`` around mid grey (1: unchanged). The defaults are the look of a spec without
    ``look:``; the flat look draws none of it."""

    exposure: float = 0.0
    white_balance: float = 4300.0
    contrast: float = 1.0


@dataclass(frozen=True)
class SceneConfig:
    domain: str
    seed: int
    room: Room
    furniture: tuple[Furniture, ...]
    agents: tuple[Agent, ...]  # agents[0] is the robot
    groups: tuple[Group, ...]
    music: bool
    work_radius: float  # radius of the robot's work-area circle (MannersDB "circle")
    lighting: Lighting
    camera: Camera
    schema: int = 1
    look: Look = Look()  # the domain's camera look (a scene file without one: the default look)

    @property
    def robot(self) -> Agent:
        return self.agents[0]

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1, sort_keys=True)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "SceneConfig":
        return _build(cls, data)

    @classmethod
    def from_json(cls, text: str) -> "SceneConfig":
        return cls.from_dict(json.loads(text))

    def replace(self, **changes: Any) -> "SceneConfig":
        return dataclasses.replace(self, **changes)


def _build(cls: type, data: Any) -> Any:
    """Rebuild nested frozen dataclasses (tuples everywhere) from plain JSON data."""
    hints = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for name, value in data.items():
        if name not in hints:
            raise EddSimError(f"{cls.__name__}: unknown field {name!r}")
        kwargs[name] = _convert(_FIELD_TYPES.get((cls, name)), value)
    return cls(**kwargs)


def _convert(target: Any, value: Any) -> Any:
    if target is None:
        return tuple(_convert(None, v) for v in value) if isinstance(value, list) else value
    if isinstance(target, tuple):  # (element dataclass,) means a tuple of them
        return tuple(_build(target[0], v) for v in value)
    return _build(target, value)


# Which fields hold nested dataclasses: (owner, field) -> class or (class,) for tuples.
_FIELD_TYPES: dict[tuple[type, str], Any] = {
    (Lighting, "lights"): (Light,),
    (SceneConfig, "room"): Room,
    (SceneConfig, "furniture"): (Furniture,),
    (SceneConfig, "agents"): (Agent,),
    (SceneConfig, "groups"): (Group,),
    (SceneConfig, "lighting"): Lighting,
    (SceneConfig, "camera"): Camera,
    (SceneConfig, "look"): Look,
}

__all__ = [
    "Agent",
    "Camera",
    "Furniture",
    "Group",
    "Light",
    "Lighting",
    "Look",
    "Room",
    "SceneConfig",
]
