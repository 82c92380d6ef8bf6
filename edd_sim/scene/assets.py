"""Procedural assets built with trimesh from the recipes in ``assets/``.

Every object becomes a few :class:`Part` s: one triangle mesh per colour, in the
object's local frame (front facing +x, z up, origin on the floor under its centre).
Meshes are cached by recipe key, in memory and as GLB files under the cache folder,
so SAPIEN loads each distinct mesh once and later scenes only place it.

Registries: ``furniture_recipes()`` (one YAML entry per kind) and ``ROBOT_MODELS``
(one builder function per robot embodiment, added with ``@ROBOT_MODELS.register("name")``).
"""

from __future__ import annotations

import hashlib
import json
from collections import OrderedDict
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path
from typing import Callable

import numpy as np
import trimesh
import yaml

from edd_sim.io import atomic_path, atomic_write
from edd_sim.resources import assets_dir, cache_dir
from edd_sim.scene.figures import MODEL_VERSION, Look, draw_look, person, person_colors, pet, pet_colors
from edd_sim.scene.scene_config import RGB, Agent, Furniture
from edd_sim.errors import EddSimError
from edd_sim.registry import Registry

Pieces = dict[str, list[trimesh.Trimesh]]  # colour role -> meshes


@dataclass(frozen=True)
class Part:
    """One render shape: a cached mesh file and its material."""

    mesh: str  # path of a GLB file in the mesh cache
    color: RGB
    roughness: float = 0.7
    metallic: float = 0.0
    material: str = ""  # textured look: a key of edd_sim.scene.textures.MATERIALS; "" draws the plain colour
    scale: float = 1.0  # uniform: people and pets are built once at unit size and scaled to their height


# ---------------------------------------------------------------- recipes
@dataclass(frozen=True)
class Recipe:
    kind: str
    size: tuple[tuple[float, float], ...]  # (length, depth, height) ranges
    palette: str
    accent: str
    parts: tuple[dict, ...]
    seats: int = 0
    seat_height: float = 0.0
    solid: bool = True
    wall: bool = False
    materials: tuple[tuple[str, str], ...] = ()  # colour role -> texture material (the textured look)


@lru_cache(maxsize=None)
def furniture_recipes() -> dict[str, Recipe]:
    path = assets_dir() / "recipes.yaml"
    recipes = {}
    for kind, entry in yaml.safe_load(path.read_text()).items():
        try:
            size = tuple(tuple(float(v) for v in entry["size"][k]) for k in ("length", "depth", "height"))
            recipes[kind] = Recipe(
                kind=kind, size=size, palette=entry["palette"], accent=entry.get("accent", entry["palette"]),
                parts=tuple(entry["parts"]), seats=int(entry.get("seats", 0)),
                seat_height=float(entry.get("seat_height", 0.0)), solid=bool(entry.get("solid", True)),
                wall=bool(entry.get("wall", False)),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise EddSimError(f"{path}: recipe {kind!r}: malformed ({exc!r})") from None
        recipes[kind] = replace(recipes[kind], materials=_recipe_materials(path, kind, entry))
    return recipes


def _recipe_materials(path: Path, kind: str, entry: dict) -> tuple[tuple[str, str], ...]:
    """A recipe's ``materials`` (colour role -> material), checked: one error naming the file, the field
    and the allowed values."""
    from edd_sim.scene.textures import MATERIALS

    given = entry.get("materials") or {}
    roles = {part.get("color", "main") for part in entry["parts"]}
    if not isinstance(given, dict):
        raise EddSimError(f"{path}: recipe {kind!r}: field 'materials': expected a mapping of colour role to "
                         f"material; allowed materials: {', '.join(MATERIALS)}")
    for role, material in given.items():
        if role not in roles:
            raise EddSimError(f"{path}: recipe {kind!r}: field 'materials.{role}': no part has this colour role; "
                             f"allowed: {', '.join(sorted(roles))}")
        if material not in MATERIALS:
            raise EddSimError(f"{path}: recipe {kind!r}: field 'materials.{role}': unknown material {material!r}; "
                             f"allowed: {', '.join(MATERIALS)}")
    return tuple((str(role), str(material)) for role, material in given.items())


def _hex(color: str) -> RGB:
    text = color.lstrip("#")
    return tuple(int(text[i : i + 2], 16) / 255 for i in (0, 2, 4))


def _recipe_piece(part: dict, sx: float, sy: float, sz: float) -> trimesh.Trimesh:
    if "box" in part:
        x0, x1, y0, y1, z0, z1 = part["box"]
        extents = [(x1 - x0) * sx, (y1 - y0) * sy, (z1 - z0) * sz]
        centre = [(x0 + x1) / 2 * sx, (y0 + y1) / 2 * sy, (z0 + z1) / 2 * sz]
        return trimesh.creation.box(extents=extents, transform=trimesh.transformations.translation_matrix(centre))
    if "cyl" in part:
        cx, cy, z0, z1, r = part["cyl"]
        radius = r * min(sx, sy) / 2
        mesh = trimesh.creation.cylinder(radius=radius, height=(z1 - z0) * sz, sections=16)
        mesh.apply_translation([cx * sx, cy * sy, (z0 + z1) / 2 * sz])
        return mesh
    if "sphere" in part:
        cx, cy, cz, r = part["sphere"]
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=r * min(sx, sy))
        mesh.apply_translation([cx * sx, cy * sy, cz * sz])
        return mesh
    raise EddSimError(f"recipe part {part!r}: expected one of box, cyl, sphere")


def furniture_parts(item: Furniture) -> list[Part]:
    """The parts of one furniture item at its size and colours."""
    recipe = furniture_recipes()[item.kind]
    length, depth, height = item.size

    def build() -> Pieces:
        pieces: Pieces = {}
        for part in recipe.parts:
            pieces.setdefault(part.get("color", "main"), []).append(_recipe_piece(part, depth, length, height))
        return pieces

    meshes = _cached_parts(("furniture", item.kind, item.size), build)
    roughness = 0.35 if item.kind in ("whiteboard", "screen", "window") else 0.75
    colors = {"main": item.color, "accent": item.accent}
    materials = dict(recipe.materials)
    return [Part(path, colors.get(role) or _hex(role), roughness, material=materials.get(role, ""))
            for role, path in meshes.items()]


# ---------------------------------------------------------------- mesh cache
# Geometry is cached by a key that leaves colours out: colours are materials.
# In memory: (folder, key) -> {colour role: GLB path}; on disk: the GLBs and a small index
# per key, so that a new process reuses them without rebuilding.
_MEMORY: dict[tuple[Path, str], dict[str, str]] = {}  # (mesh folder, digest) -> role -> GLB path
# The arrays each GLB holds (float32 vertices, faces), kept beside it as ``<mesh>.arrays.npy`` and, for the
# meshes this process built lately, in memory: a render hands them to SAPIEN instead of importing the file
# (``benchmarks/bench_demo_steps.py --only plain``). Bounded: most people are new each scene.
_BUILT: OrderedDict[str, tuple[np.ndarray, np.ndarray]] = OrderedDict()
BUILT_KEEP = 512


def arrays_file(path: str | Path) -> Path:
    return Path(path).with_suffix(".arrays.npy")


def built_mesh(path: str) -> tuple[np.ndarray, np.ndarray] | None:
    """(float32 vertices V x 3, int64 faces F x 3) of the mesh cache's GLB ``path``, exactly the arrays the
    file holds: from memory if this process built it lately, else from its arrays file. A GLB without one
    (made before they were kept) is parsed once and given one; None where ``path`` is no readable GLB."""
    path = str(path)
    if path in _BUILT:
        return _BUILT[path]
    try:
        with open(arrays_file(path), "rb") as f:
            return _remember(path, np.load(f), np.load(f))
    except (OSError, ValueError, EOFError):
        pass
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except (OSError, ValueError):
        return None
    _write_arrays(Path(path), mesh)
    return _BUILT[path]


def _remember(path: str, vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    _BUILT[path] = arrays = (np.asarray(vertices, np.float32), np.asarray(faces, np.int64))
    while len(_BUILT) > BUILT_KEEP:
        _BUILT.popitem(last=False)
    return arrays


def _write_arrays(path: Path, mesh: trimesh.Trimesh) -> None:
    vertices, faces = _remember(str(path), mesh.vertices, mesh.faces)
    with atomic_path(arrays_file(path), ".npy", tidy=False) as tmp, open(tmp, "wb") as f:
        np.save(f, vertices)
        np.save(f, faces)


def _write_mesh(path: Path, mesh: trimesh.Trimesh) -> None:
    """The GLB, and its arrays beside it (written first: a GLB is never newer than its arrays)."""
    _write_arrays(path, mesh)
    atomic_write(path, mesh.export(file_type="glb"), tidy=False)


def _cached_parts(key: tuple, build: Callable[[], Pieces]) -> dict[str, str]:
    digest = hashlib.sha1(repr(key).encode()).hexdigest()[:20]
    folder = cache_dir() / "meshes"
    if (folder, digest) in _MEMORY:
        return _MEMORY[folder, digest]
    index = folder / f"{digest}.json"
    if index.exists():
        paths = json.loads(index.read_text())
    else:
        folder.mkdir(parents=True, exist_ok=True)
        paths = {}
        for n, (role, meshes) in enumerate(build().items()):
            mesh = trimesh.util.concatenate(meshes)
            path = folder / f"{digest}-{n}.glb"
            _write_mesh(path, mesh)
            paths[role] = str(path)
        atomic_write(index, json.dumps(paths).encode(), tidy=False)
    _MEMORY[folder, digest] = paths
    return paths


# ---------------------------------------------------------------- primitives
def _cyl(a: np.ndarray, b: np.ndarray, radius: float) -> trimesh.Trimesh:
    """A cylinder between two points."""
    mesh = trimesh.creation.cylinder(radius=radius, segment=np.array([a, b], float), sections=12)
    return mesh


def _ball(c, radius: float, subdivisions: int = 2) -> trimesh.Trimesh:
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    mesh.apply_translation(c)
    return mesh


def _box(c, extents) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents, transform=trimesh.transformations.translation_matrix(c))


def _lathe(profile: list[tuple[float, float]], sections: int = 24) -> trimesh.Trimesh:
    """A surface of revolution about z from (radius, z) points."""
    return trimesh.creation.revolve(np.array(profile, float), sections=sections)


# ---------------------------------------------------------------- robots
ROBOT_MODELS: Registry[Callable[[float], Pieces]] = Registry("robot model")
"""The robot embodiments by name, each a function of the robot's height returning its pieces
(``@ROBOT_MODELS.register("pepper")``, ``ROBOT_MODELS.get(name)``, ``ROBOT_MODELS.names()``)."""


WHITE, DARK, BLACK, GREY = "white", "dark", "black", "grey"
ROBOT_COLORS: dict[str, RGB] = {
    WHITE: (0.93, 0.93, 0.92), DARK: (0.08, 0.1, 0.14), BLACK: (0.03, 0.03, 0.03), GREY: (0.55, 0.56, 0.58),
}


@ROBOT_MODELS.register("pepper")
def _pepper(height: float) -> Pieces:
    """A Pepper-like humanoid: white, tapered base, chest tablet, round head, two arms."""
    k = height / 1.2
    p: Pieces = {WHITE: [], DARK: [], BLACK: [], GREY: []}
    body = [(0.0, 0.0), (0.24, 0.0), (0.25, 0.04), (0.2, 0.2), (0.13, 0.5), (0.11, 0.58), (0.15, 0.72),
            (0.17, 0.86), (0.12, 0.93), (0.05, 0.95), (0.0, 0.95)]
    p[WHITE].append(_lathe([(r * k, z * k) for r, z in body]))
    p[GREY].append(_lathe([(0.0, 0.0), (0.245 * k, 0.0), (0.248 * k, 0.035 * k), (0.0, 0.035 * k)]))
    head_c = np.array([0, 0, 1.07 * k])
    p[WHITE].append(_ball(head_c, 0.125 * k, 3))
    for side in (-1, 1):
        p[BLACK].append(_ball(head_c + [0.105 * k, side * 0.045 * k, 0.01 * k], 0.026 * k, 1))  # eyes
        shoulder = np.array([0, side * 0.2 * k, 0.86 * k])
        elbow = shoulder + [0.04 * k, side * 0.03 * k, -0.2 * k]
        hand = elbow + [0.16 * k, 0, -0.08 * k]
        p[WHITE].append(_ball(shoulder, 0.055 * k, 1))
        p[WHITE].append(_cyl(shoulder, elbow, 0.042 * k))
        p[WHITE].append(_cyl(elbow, hand, 0.036 * k))
        p[GREY].append(_ball(elbow, 0.04 * k, 1))  # elbow joint
        p[GREY].append(_ball(hand, 0.04 * k, 1))
        for finger in (-1, 0, 1):  # three fingers curled forward
            tip = hand + [0.07 * k, side * 0.004 * k + finger * 0.022 * k, -0.03 * k]
            p[GREY].append(_cyl(hand + [0.02 * k, finger * 0.02 * k, 0], tip, 0.011 * k))
        p[GREY].append(_cyl(head_c + [0, side * 0.112 * k, 0], head_c + [0, side * 0.128 * k, 0], 0.05 * k))  # ears
        p[DARK].append(_cyl(head_c + [0.112 * k, side * 0.045 * k, 0.01 * k],
                            head_c + [0.12 * k, side * 0.047 * k, 0.01 * k], 0.036 * k))  # the eyes' LED rims
    p[GREY].append(_lathe([(0.0, 0.545 * k), (0.118 * k, 0.545 * k), (0.118 * k, 0.565 * k), (0.0, 0.565 * k)]))  # hip
    p[GREY].append(_lathe([(0.0, 0.93 * k), (0.07 * k, 0.93 * k), (0.06 * k, 0.965 * k), (0.0, 0.965 * k)]))  # neck
    p[DARK].append(_box(head_c + [0.112 * k, 0, -0.055 * k], [0.01 * k, 0.04 * k, 0.006 * k]))  # mouth
    p[DARK].append(_box([0.158 * k, 0, 0.76 * k], [0.02 * k, 0.2 * k, 0.14 * k]))  # tablet
    p[GREY].append(_box([0.15 * k, 0, 0.76 * k], [0.02 * k, 0.23 * k, 0.17 * k]))
    return p


@ROBOT_MODELS.register("nao")
def _nao(height: float) -> Pieces:
    """A NAO-like small humanoid (about 0.58 m): white and grey shell, two legs, big round head."""
    k = height / 0.58
    p: Pieces = {WHITE: [], GREY: [], BLACK: [], DARK: []}
    for side in (-1, 1):
        p[GREY].append(_box([0.02 * k, side * 0.05 * k, 0.015 * k], [0.1 * k, 0.055 * k, 0.03 * k]))  # feet
        p[WHITE].append(_cyl([0, side * 0.05 * k, 0.03 * k], [0, side * 0.05 * k, 0.26 * k], 0.033 * k))
        shoulder = np.array([0, side * 0.1 * k, 0.42 * k])
        hand = shoulder + [0.05 * k, side * 0.03 * k, -0.2 * k]
        p[WHITE].append(_cyl(shoulder, hand, 0.026 * k))
        p[GREY].append(_ball(hand, 0.025 * k, 1))
    p[WHITE].append(_box([0, 0, 0.36 * k], [0.1 * k, 0.16 * k, 0.2 * k]))  # torso
    p[GREY].append(_box([0.051 * k, 0, 0.37 * k], [0.005 * k, 0.08 * k, 0.07 * k]))  # chest plate
    head_c = np.array([0, 0, 0.51 * k])
    p[WHITE].append(_ball(head_c, 0.068 * k, 3))
    p[GREY].append(_cyl(head_c + [0, -0.072 * k, 0], head_c + [0, 0.072 * k, 0], 0.035 * k))  # "ears"
    for side in (-1, 1):
        p[BLACK].append(_ball(head_c + [0.058 * k, side * 0.025 * k, 0.008 * k], 0.014 * k, 1))
    return p


@ROBOT_MODELS.register("pr2")
def _pr2(height: float) -> Pieces:
    """A PR2-like mobile manipulator (about 1.35 m): square base, grey column, two arms, sensor head."""
    k = height / 1.35
    p: Pieces = {WHITE: [], GREY: [], BLACK: [], DARK: []}
    p[GREY].append(_box([0, 0, 0.14 * k], [0.66 * k, 0.66 * k, 0.28 * k]))  # base
    for sx in (-1, 1):
        for sy in (-1, 1):
            p[BLACK].append(_cyl([sx * 0.27 * k, sy * 0.27 * k, 0.0], [sx * 0.27 * k, sy * 0.27 * k, 0.06 * k], 0.05 * k))
    p[GREY].append(_box([-0.12 * k, 0, 0.7 * k], [0.24 * k, 0.4 * k, 0.84 * k]))  # spine
    p[WHITE].append(_box([-0.05 * k, 0, 1.02 * k], [0.34 * k, 0.44 * k, 0.2 * k]))  # shoulders
    for side in (-1, 1):
        shoulder = np.array([0.05 * k, side * 0.19 * k, 1.0 * k])
        elbow = shoulder + [0.3 * k, 0, -0.1 * k]
        wrist = elbow + [0.22 * k, 0, -0.12 * k]
        p[WHITE].append(_cyl(shoulder, elbow, 0.06 * k))
        p[GREY].append(_cyl(elbow, wrist, 0.045 * k))
        p[DARK].append(_box(wrist + [0.05 * k, 0, 0], [0.08 * k, 0.06 * k, 0.03 * k]))  # gripper
    p[DARK].append(_box([0.0, 0, 1.24 * k], [0.16 * k, 0.3 * k, 0.12 * k]))  # head sensors
    p[BLACK].append(_cyl([0.08 * k, -0.07 * k, 1.24 * k], [0.1 * k, -0.07 * k, 1.24 * k], 0.03 * k))
    p[BLACK].append(_cyl([0.08 * k, 0.07 * k, 1.24 * k], [0.1 * k, 0.07 * k, 1.24 * k], 0.03 * k))
    return p


# ---------------------------------------------------------------- agents
def agent_parts(agent: Agent, look: Look | None = None) -> list[Part]:
    """The parts of one social agent in its local frame (facing +x); ``look`` is its
    :func:`edd_sim.scene.figures.agent_look` (None: the one drawn for agent 0 of seed 0)."""
    height = round(agent.height, 2)
    if agent.kind == "robot":
        meshes = _cached_parts(("robot", MODEL_VERSION, agent.model, height), lambda: ROBOT_MODELS[agent.model](height))
        return [Part(path, ROBOT_COLORS[role], 0.35) for role, path in meshes.items()]
    look = look or draw_look(agent, 0, 0)
    if agent.kind in ("dog", "cat"):  # built at unit shoulder height, scaled to the pet's
        meshes = _cached_parts(("pet", MODEL_VERSION, agent.kind, look.coat, look.floppy),
                               lambda: pet(1.0, agent.kind == "cat", look))
        colors = pet_colors(agent, look)
    else:  # built at unit height with the seat at its share of the person's height (to 2 %)
        seat = round(round(agent.seat_height / height * 50) / 50, 2) if agent.posture != "standing" else 0.0
        meshes = _cached_parts(("person", MODEL_VERSION, agent.kind, agent.posture, seat, look.geometry_key()),
                               lambda: person(1.0, agent.posture, seat_height=seat, child=agent.kind == "child",
                                              look=look))
        colors = person_colors(agent, look)
    return [Part(path, colors[role], SHINY.get(role, 0.85), scale=height) for role, path in meshes.items()]


SHINY = {"eyes": 0.2, "eye": 0.2, "nose": 0.4, "shoes": 0.5}


WORK_CIRCLE_COLOR: RGB = (0.98, 0.78, 0.1)


def work_circle_part(radius: float) -> Part:
    """A thin ring on the floor marking the robot's work area (radius to 5 cm)."""
    radius = max(round(radius * 20) / 20, 0.1)

    def build() -> Pieces:
        from shapely.geometry import Point

        ring = Point(0, 0).buffer(radius, quad_segs=24).difference(Point(0, 0).buffer(radius - 0.03, quad_segs=24))
        return {"ring": [trimesh.creation.extrude_polygon(ring, height=0.004)]}

    return Part(_cached_parts(("work-circle", radius), build)["ring"], WORK_CIRCLE_COLOR, 0.6)
