"""People and pets as meshes: heads with hair and faces, layered and patterned clothes, posed limbs, furred pets.

Each builder returns :data:`Pieces` (colour role -> meshes) in the agent's local frame
(facing +x, z up, origin on the floor under the agent) like the other asset builders.

Looks: what a SceneConfig does not say about an agent (hair style, clothing cut and
pattern, shoes, eyes, walking or talking pose, a pet's coat) is a :class:`Look`, drawn
by :func:`agent_look` from the scene seed and the agent's index with a generator of its
own (stage ``"appearance"``), so the same SceneConfig always gives the same pictures
and nothing the labels read from the SceneConfig changes. Colours the SceneConfig
holds (skin, hair, top, bottom; pets' fur and markings) are used as they are; the
others are derived from them and the look.

Patterns are geometry: stripes and checks are bands and cells of the torso's mesh
in two colour roles, so they need no textures.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import trimesh

from edd_sim.scene.scene_config import RGB, Agent, SceneConfig

Pieces = dict[str, list[trimesh.Trimesh]]
LOOK_STAGE = "appearance"
MODEL_VERSION = 7  # part of the mesh cache's keys: bump it whenever the builders' geometry or roles change

HAIR_STYLES = ("short", "crop", "long", "bun", "ponytail", "curly")
PATTERNS = ("plain", "stripes", "checks", "print", "jacket", "raglan")
COATS_DOG = ("solid", "bicolour", "saddle", "spots")
COATS_CAT = ("solid", "tabby", "tuxedo", "spots")
SHOES = ("#1a1a1a", "#3b2a20", "#efefef", "#5b4636", "#2b3a55", "#777777", "#8a1c1c")
IRIS = ("#2a1a10", "#3b2414", "#22405f", "#33492a", "#141414")  # dark: eyes are a few pixels
PATTERN_COLOURS = ("#f2f0ea", "#1c1c1c", "#c8a165", "#9b2226", "#264653", "#e9c46a", "#7fb3d5", "#e5989b",
                   "#2a9d8f", "#bc6c25")
PET_EYE: RGB = (0.06, 0.05, 0.04)


@dataclass(frozen=True)
class Look:
    """The appearance an agent's SceneConfig entry leaves open (geometry fields, then colours)."""

    hair: str = "short"
    pattern: str = "plain"
    sleeves: str = "long"  # long | short
    legwear: str = "trousers"  # trousers | shorts | skirt
    pose: str = "idle"  # idle | walk | talk (standing people)
    side: int = 1  # which leg leads / which arm gestures
    coat: str = "solid"  # pets
    floppy: bool = True  # dogs' ears
    lie_shift: float = 0.0  # lying people: where the body's middle is along the seat (local y), in heights
    lie_dir: int = 1  # and which way the head points (+y or -y)
    top2: RGB = (0.95, 0.94, 0.9)  # pattern colour (stripes, checks, print, shirt under a jacket)
    accent: RGB = (0.6, 0.1, 0.1)  # tie
    shoes: RGB = (0.1, 0.1, 0.1)
    iris: RGB = (0.23, 0.14, 0.08)

    def geometry_key(self) -> tuple:
        return (self.hair, self.pattern, self.sleeves, self.legwear, self.pose, self.side, self.coat, self.floppy,
                self.lie_shift, self.lie_dir)


def _hex(color: str) -> RGB:
    text = color.lstrip("#")
    return tuple(int(text[i: i + 2], 16) / 255 for i in (0, 2, 4))


def _luma(c) -> float:
    return 0.3 * c[0] + 0.59 * c[1] + 0.11 * c[2]


def look_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of one agent's look: stage ``appearance``, independent of every sampling stage."""
    return np.random.default_rng([int(seed), zlib.crc32(LOOK_STAGE.encode()), int(index)])


def _outfits(child: bool, n: int) -> tuple[tuple[str, str, str, str], ...]:
    """A fixed wardrobe of (hair, pattern, sleeves, legwear) cuts: colours vary freely, cuts come from a
    short list so that built meshes are shared between agents (and cached) instead of rebuilt for each."""
    rng = np.random.default_rng(zlib.crc32(b"wardrobe-child" if child else b"wardrobe-adult"))
    out = []
    for i in range(n):
        pattern = PATTERNS[i % len(PATTERNS)]
        if child and pattern == "jacket":
            pattern = "stripes"
        hair = HAIR_STYLES[int(rng.integers(len(HAIR_STYLES)))]
        sleeves = "short" if rng.random() < (0.5 if child else 0.3) and pattern != "jacket" else "long"
        v = rng.random()
        legwear = "shorts" if v < (0.4 if child else 0.1) else "skirt" if v > (0.8 if child else 0.78) else "trousers"
        out.append((hair, pattern, sleeves, legwear))
    return tuple(out)


OUTFITS = {"adult": _outfits(False, 12), "child": _outfits(True, 8)}


def draw_look(agent: Agent, seed: int, index: int) -> Look:
    """An agent's look from the scene seed and its index (always the same draws in the same order)."""
    rng = look_rng(seed, index)
    u = rng.random(12)
    outfits = OUTFITS.get(agent.kind, OUTFITS["adult"])
    hair, pattern, sleeves, legwear = outfits[int(u[0] * len(outfits))]
    if agent.posture == "standing" and agent.group < 0:
        pose = "walk" if u[4] < 0.5 else "idle"
    elif agent.posture == "standing":
        pose = "talk" if u[4] < 0.45 else "idle"
    else:
        pose = "idle"
    candidates = [_hex(PATTERN_COLOURS[int(v * len(PATTERN_COLOURS))]) for v in u[5:8]]
    top2 = max(candidates, key=lambda c: abs(_luma(c) - _luma(agent.top)))  # the most contrasting of three
    pets = COATS_CAT if agent.kind == "cat" else COATS_DOG
    return Look(
        hair=hair, pattern=pattern, sleeves=sleeves, legwear=legwear, pose=pose, side=1 if u[8] < 0.5 else -1,
        coat=pets[int(u[9] * len(pets))], floppy=bool(u[10] < 0.6),
        top2=top2, accent=_hex(PATTERN_COLOURS[int(u[11] * len(PATTERN_COLOURS))]),
        shoes=_hex(SHOES[int(rng.integers(len(SHOES)))]), iris=_hex(IRIS[int(rng.integers(len(IRIS)))]),
    )


def agent_look(config: SceneConfig, index: int) -> Look:
    """The look of ``config.agents[index]``; a lying person is laid along its sofa, clear of the others on it."""
    agent = config.agents[index]
    look = draw_look(agent, config.seed, index)
    if agent.posture != "lying" or not 0 <= agent.seat < len(config.furniture):
        return look
    sofa = config.furniture[agent.seat]
    ax, ay = -math.sin(math.radians(sofa.yaw)), math.cos(math.radians(sofa.yaw))  # the sofa's length axis
    along = (agent.x - sofa.x) * ax + (agent.y - sofa.y) * ay
    lo, hi = -sofa.size[0] / 2 + 0.05, sofa.size[0] / 2 - 0.05
    for j, other in enumerate(config.agents):
        if j != index and other.seat == agent.seat and other.kind != "robot":
            at = (other.x - sofa.x) * ax + (other.y - sofa.y) * ay
            lo, hi = (max(lo, at + 0.3), hi) if at < along else (lo, min(hi, at - 0.3))
    length = agent.height
    middle = (lo + hi) / 2 if hi - lo < length else min(max(along, lo + length / 2), hi - length / 2)
    return Look(**{**look.__dict__, "lie_shift": round(round((middle - along) / length * 20) / 20, 2), "lie_dir": look.side})


def person_colors(agent: Agent, look: Look) -> dict[str, RGB]:
    skin = np.asarray(agent.skin, float)
    return {
        "skin": agent.skin, "skin_shade": tuple(skin * 0.78 + np.array([0.12, 0.02, 0.02])), "eyes": look.iris,
        "hair": agent.hair, "top": agent.top, "top2": look.top2,
        "accent": look.accent, "bottom": agent.bottom, "shoes": look.shoes,
    }


def pet_colors(agent: Agent, look: Look) -> dict[str, RGB]:
    fur, marks = np.asarray(agent.top, float), np.asarray(agent.bottom, float)
    if np.abs(fur - marks).max() < 0.15:  # same fur twice: the markings a lighter or darker shade of it
        marks = fur * 0.45 if _luma(fur) > 0.45 else fur * 0.4 + 0.6
    return {"fur": agent.top, "marks": tuple(marks), "eye": PET_EYE}


# ---------------------------------------------------------------- primitives
# Built from cached unit shapes with numpy (trimesh meshes made with process=False): a person
# is some hundred primitives, and building one must stay a small share of rendering a frame.
def _mesh(vertices, faces) -> trimesh.Trimesh:
    return trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces, np.int64), process=False)


def _compact(vertices, faces) -> trimesh.Trimesh:
    """A mesh of only the vertices ``faces`` use (a part cut out of a bigger mesh)."""
    faces = np.asarray(faces, np.int64)
    used, inverse = np.unique(faces, return_inverse=True)
    return _mesh(np.asarray(vertices)[used], inverse.reshape(faces.shape))


@lru_cache(maxsize=None)
def _unit_sphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    return np.array(mesh.vertices), np.array(mesh.faces)


@lru_cache(maxsize=None)
def _tube_faces(n: int) -> np.ndarray:
    """Faces of a closed tube: vertex 0 bottom centre, 1..n bottom ring, n+1..2n top ring, 2n+1 top centre,
    then both rings again for the caps (so that smoothed normals stay radial on the side)."""
    j = np.arange(n)
    k = (j + 1) % n
    side = np.concatenate([np.stack([1 + j, 1 + k, n + 1 + k], 1), np.stack([1 + j, n + 1 + k, n + 1 + j], 1)])
    b, t = 2 * n + 2, 3 * n + 2
    caps = np.concatenate([np.stack([np.zeros(n, int), b + k, b + j], 1), np.stack([np.full(n, 2 * n + 1), t + j, t + k], 1)])
    return np.concatenate([side, caps])


def _frustum(a, b, r1: float, r2: float, sections: int = 8) -> trimesh.Trimesh:
    """A closed truncated cone from point a (radius r1) to b (radius r2)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    axis = (b - a) / max(float(np.linalg.norm(b - a)), 1e-9)
    e1 = np.cross(axis, [0.0, 0.0, 1.0] if abs(axis[2]) < 0.9 else [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    t = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    ring = np.cos(t)[:, None] * e1 + np.sin(t)[:, None] * e2
    verts = np.concatenate([a[None], a + r1 * ring, b + r2 * ring, b[None], a + r1 * ring, b + r2 * ring])
    return _mesh(verts, _tube_faces(sections))


def _ellipsoid(c, radii, subdivisions: int = 2) -> trimesh.Trimesh:
    verts, faces = _unit_sphere(subdivisions)
    return _mesh(verts * np.asarray(radii, float) + np.asarray(c, float), faces)


def _ball(c, radius: float, subdivisions: int = 1) -> trimesh.Trimesh:
    return _ellipsoid(c, (radius, radius, radius), subdivisions)


def _transform(meshes, matrix: np.ndarray) -> None:
    for mesh in meshes:
        mesh.vertices = mesh.vertices @ matrix[:3, :3].T + matrix[:3, 3]


def _split(mesh: trimesh.Trimesh, inside) -> tuple[trimesh.Trimesh | None, trimesh.Trimesh | None]:
    """The faces of ``mesh`` whose centroid ``inside(points)`` holds, and the others."""
    verts, faces = mesh.vertices, mesh.faces
    mask = np.asarray(inside(verts[faces].mean(axis=1)), bool)
    return tuple(_compact(verts, faces[sel]) if sel.any() else None for sel in (mask, ~mask))


def _add_split(p: Pieces, mesh, inside, role_in: str, role_out: str) -> None:
    a, b = _split(mesh, inside)
    if a is not None:
        p[role_in].append(a)
    if b is not None:
        p[role_out].append(b)


def _lathe(profile, sections: int, xscale: float, role_of) -> Pieces:
    """A surface of revolution about z from (radius, z) rings, squashed to ``xscale`` along x, each
    quad in the colour role ``role_of(z, angle)`` gives (angle 0 = +x, counter-clockwise)."""
    prof = np.asarray(profile, float)
    ang = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    r, z = prof[:, 0][:, None], prof[:, 1][:, None]
    verts = np.stack([r * np.cos(ang) * xscale, r * np.sin(ang), np.repeat(z, sections, 1)], -1).reshape(-1, 3)
    out: dict[str, list] = {}
    mid_angles = (ang + np.pi / sections + np.pi) % (2 * np.pi) - np.pi
    for i in range(len(prof) - 1):
        zm = (prof[i, 1] + prof[i + 1, 1]) / 2
        for j in range(sections):
            k = (j + 1) % sections
            v00, v01, v10, v11 = i * sections + j, i * sections + k, (i + 1) * sections + j, (i + 1) * sections + k
            out.setdefault(role_of(zm, mid_angles[j]), []).extend([(v00, v01, v11), (v00, v11, v10)])
    return {role: [_compact(verts, f)] for role, f in out.items()}


def _merge(p: Pieces, more: Pieces) -> None:
    for role, meshes in more.items():
        p.setdefault(role, []).extend(meshes)


def _knee(hip, ankle, thigh: float, shin: float, bend) -> np.ndarray:
    """The knee of a two-link leg from hip to ankle, bent toward ``bend``."""
    hip, ankle = np.asarray(hip, float), np.asarray(ankle, float)
    d = ankle - hip
    dist = min(float(np.linalg.norm(d)), thigh + shin - 1e-4)
    unit = d / max(np.linalg.norm(d), 1e-9)
    along = (thigh ** 2 - shin ** 2 + dist ** 2) / (2 * dist)
    perp = np.asarray(bend, float) - unit * np.dot(bend, unit)
    perp /= max(np.linalg.norm(perp), 1e-9)
    return hip + unit * along + perp * math.sqrt(max(thigh ** 2 - along ** 2, 0.0))


# ---------------------------------------------------------------- people
def person(height: float, posture: str, *, seat_height: float, child: bool, look: Look) -> Pieces:
    """A person standing (idle, walking or talking), sitting on a seat of ``seat_height`` or lying on it."""
    b = _body(height, posture, child, look)
    u = b.u
    p: Pieces = {role: [] for role in ("skin", "skin_shade", "eyes", "hair", "top", "top2", "accent", "bottom", "shoes")}
    hip_z, legs = _sitting_legs(b, seat_height) if b.sitting else _standing_legs(b)
    _add_legs(p, b, legs)
    shoulder_z = hip_z + (b.shoulder_std - b.hip_std)
    waist = hip_z + 0.09 * u
    upper = _torso(b, hip_z, shoulder_z, waist)
    if look.legwear == "skirt" and not b.sitting:
        knee_z = max(k[1][2] for k in legs)
        skirt = _frustum([0, 0, waist], [0, 0, knee_z + 0.03 * u], 0.09 * u, 0.13 * u, 12)
        skirt.vertices = skirt.vertices * [0.8, 1, 1]
        p["bottom"].append(skirt)
    for s in (-1, 1):
        _add_arm(upper, b, s, shoulder_z)
    _add_head(upper, b, shoulder_z)
    if b.sitting:  # lean back a little
        lean = trimesh.transformations.rotation_matrix(-0.12, [0, 1, 0], point=[0, 0, hip_z])
        _transform([m for ms in upper.values() for m in ms], lean)
    _merge(p, upper)
    if posture == "lying":
        _lay_down(p, seat_height, look, u)
    return {role: meshes for role, meshes in p.items() if meshes}


@dataclass(frozen=True)
class _Body:
    """A person's proportions (lengths in metres, ``u`` the height) and the pose its limbs take."""

    u: float
    child: bool
    sitting: bool
    pose: str  # the standing pose (idle, walk, talk); idle for sitting and lying people
    look: Look
    head_r: float
    shoulder_std: float  # the shoulders' height standing
    hip_std: float  # the hip joints' height standing
    thick: float  # limb thickness factor
    thigh_len: float
    shin_len: float


def _body(height: float, posture: str, child: bool, look: Look) -> _Body:
    """The proportions of a person of ``height`` (children: a bigger head, lower hips, thicker limbs)."""
    u = height
    head_r = (0.078 if child else 0.062) * u
    shoulder_std = u - 2.2 * head_r - (0.03 if child else 0.035) * u
    hip_std = (0.44 if child else 0.49) * u
    thick = 1.12 if child else 1.0  # children's limbs are relatively thicker
    thigh_len, shin_len = (hip_std - 0.045 * u) * 0.51, (hip_std - 0.045 * u) * 0.49
    pose = look.pose if posture == "standing" else "idle"
    return _Body(u, child, posture == "sitting", pose, look, head_r, shoulder_std, hip_std, thick, thigh_len, shin_len)


def _sitting_legs(b: _Body, seat_height: float) -> tuple[float, list]:
    """``(hip height, [(hip, knee, ankle)] per leg)`` on a seat of ``seat_height``: thighs level, or up over
    low seats, feet on the floor."""
    u, thigh_len, shin_len = b.u, b.thigh_len, b.shin_len
    hip_z = seat_height + 0.045 * u * b.thick
    feet_z = 0.045 * u
    knee_z = min(hip_z + 0.6 * thigh_len, max(hip_z, feet_z + shin_len))  # thighs level, or up over low seats
    knee_x = math.sqrt(max(thigh_len ** 2 - (knee_z - hip_z) ** 2, 0.0))
    legs = [(np.array([0, s * 0.05 * u, hip_z]), np.array([knee_x, s * 0.06 * u, knee_z]),
             np.array([knee_x + 0.03 * u, s * 0.06 * u, max(knee_z - shin_len, feet_z)])) for s in (-1, 1)]
    return hip_z, legs


def _standing_legs(b: _Body) -> tuple[float, list]:
    """``(hip height, [(hip, knee, ankle)] per leg)`` standing; walking, the ``look.side`` leg leads."""
    u = b.u
    hip_z = b.hip_std - (0.015 * u if b.pose == "walk" else 0.0)
    legs = []
    for s in (-1, 1):
        hip = np.array([0, s * 0.05 * u, hip_z])
        if b.pose == "walk":
            lead = s == b.look.side
            ankle = np.array([0.15 * u, s * 0.055 * u, 0.045 * u]) if lead else np.array(
                [-0.13 * u, s * 0.055 * u, 0.075 * u])
        else:
            ankle = np.array([0.0, s * 0.06 * u, 0.045 * u])
        legs.append((hip, _knee(hip, ankle, b.thigh_len, b.shin_len, [1, 0, 0]), ankle))
    return hip_z, legs


def _add_legs(p: Pieces, b: _Body, legs: list) -> None:
    """Thighs, knees, shins and shoes of each ``(hip, knee, ankle)``, in the colours of the legwear."""
    u, thick, look = b.u, b.thick, b.look
    for hip, knee, ankle in legs:
        thigh_role = "skin" if look.legwear == "skirt" and not b.sitting else "bottom"
        if look.legwear == "shorts":
            mid = hip + (knee - hip) * 0.6
            p["bottom"].append(_frustum(hip, mid, 0.05 * u * thick, 0.044 * u * thick))
            p["skin"].append(_frustum(mid, knee, 0.038 * u * thick, 0.034 * u * thick))
            p["skin"].append(_ball(knee, 0.034 * u * thick, 0))
        else:
            p[thigh_role].append(_frustum(hip, knee, 0.047 * u * thick, 0.036 * u * thick))
            p[thigh_role].append(_ball(knee, 0.036 * u * thick))
        shin_role = "bottom" if look.legwear == "trousers" else "skin"
        p[shin_role].append(_frustum(knee, ankle, 0.035 * u * thick, 0.026 * u * thick))
        p["shoes"].append(_ellipsoid(ankle + [0.035 * u, 0, -0.015 * u], (0.07 * u, 0.032 * u, 0.03 * u), 1))


def _torso(b: _Body, hip_z: float, shoulder_z: float, waist: float) -> Pieces:
    """The torso from hips to shoulders: the pelvis in the trousers' colour, above the waist the top in its
    pattern (stripes, checks, a chest print, a jacket over a shirt and tie)."""
    u, look, child = b.u, b.look, b.child
    sections = 12
    zs = np.linspace(hip_z - 0.03 * u, shoulder_z, 13)
    knots = np.array([[0.075, hip_z - 0.03 * u], [0.092, hip_z + 0.03 * u], [0.086, waist], [0.082, hip_z + 0.15 * u],
                      [0.097, shoulder_z - 0.12 * u], [0.1, shoulder_z - 0.04 * u], [0.088, shoulder_z]], float)
    knots[:, 0] *= u
    radii = np.interp(zs, knots[:, 1], knots[:, 0])
    profile = [(0.0, zs[0])] + list(zip(radii, zs)) + [(0.045 * u, shoulder_z + 0.02 * u), (0.0, shoulder_z + 0.03 * u)]
    chest = (shoulder_z - 0.17 * u, shoulder_z - 0.06 * u)
    band = 0.033 * u

    def role_of(z: float, angle: float) -> str:
        if z < waist:
            return "bottom"
        if look.pattern == "stripes":
            return "top2" if int((z - waist) / band) % 2 else "top"
        if look.pattern == "checks":
            return "top2" if (int((z - waist) / (0.04 * u)) + int((angle + np.pi) / (2 * np.pi / 6))) % 2 else "top"
        if look.pattern == "print" and chest[0] < z < chest[1] and abs(angle) < 0.6:
            return "top2"
        if look.pattern == "jacket" and abs(angle) < 0.35 and z > waist + 0.06 * u:
            return "accent" if abs(angle) < 0.12 and z < shoulder_z - 0.03 * u and not child else "top2"
        return "top"

    upper: Pieces = {}
    _merge(upper, _lathe(profile, sections, 0.7 if child else 0.6, role_of))
    return upper


def _arm_joints(b: _Body, s: int, shoulder: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(elbow, wrist)`` of the arm on side ``s``: hands on the lap sitting, swinging opposite the leading leg
    walking, the ``look.side`` arm raised talking, else hanging."""
    upper_len, fore_len = 0.175 * b.u, 0.15 * b.u
    if b.sitting:
        elbow = shoulder + upper_len * np.array([0.3, 0.05 * s, -0.95])
        wrist = elbow + fore_len * np.array([0.85, -0.1 * s, -0.5])  # hands on the lap
    elif b.pose == "walk":
        swing = 0.3 * (-1 if s == b.look.side else 1)  # the arm opposite the leading leg swings forward
        elbow = shoulder + upper_len * np.array([math.sin(swing), 0.08 * s, -math.cos(swing)])
        wrist = elbow + fore_len * np.array([math.sin(swing + 0.3), 0.05 * s, -math.cos(swing + 0.3)])
    elif b.pose == "talk" and s == b.look.side:
        elbow = shoulder + upper_len * np.array([0.25, 0.12 * s, -0.96])
        wrist = elbow + fore_len * np.array([0.93, -0.2 * s, 0.3])
    else:
        elbow = shoulder + upper_len * np.array([0.03, 0.12 * s, -0.99])
        wrist = elbow + fore_len * np.array([0.15, 0.04 * s, -0.99])
    return elbow, wrist


def _add_arm(upper: Pieces, b: _Body, s: int, shoulder_z: float) -> None:
    """The arm on side ``s``: shoulder, sleeve (short or long, raglan sleeves in the pattern colour), forearm
    and hand."""
    u, thick, look = b.u, b.thick, b.look
    fore_len = 0.15 * u
    sleeve = "top2" if look.pattern == "raglan" else "top"
    shoulder = np.array([0, s * 0.112 * u, shoulder_z - 0.035 * u])
    elbow, wrist = _arm_joints(b, s, shoulder)
    upper.setdefault(sleeve, []).append(_ball(shoulder, 0.033 * u * thick))
    if look.sleeves == "short":
        cuff = shoulder + (elbow - shoulder) * 0.5
        upper[sleeve].append(_frustum(shoulder, cuff, 0.036 * u * thick, 0.034 * u * thick))
        upper.setdefault("skin", []).append(_frustum(cuff, elbow, 0.028 * u * thick, 0.026 * u * thick))
        fore_role = "skin"
    else:
        upper[sleeve].append(_frustum(shoulder, elbow, 0.034 * u * thick, 0.029 * u * thick))
        fore_role = sleeve
    upper.setdefault(fore_role, []).append(_ball(elbow, 0.028 * u * thick, 0))
    upper[fore_role].append(_frustum(elbow, wrist, 0.028 * u * thick, 0.022 * u * thick))
    hand_dir = (wrist - elbow) / fore_len
    upper.setdefault("skin", []).append(_frustum(wrist, wrist + hand_dir * 0.06 * u, 0.021 * u, 0.019 * u, 6))
    upper["skin"].append(_ball(wrist + hand_dir * 0.065 * u, 0.02 * u, 0))


def _add_head(upper: Pieces, b: _Body, shoulder_z: float) -> None:
    """The neck and the head above the shoulders."""
    u, thick, head_r = b.u, b.thick, b.head_r
    head_c = np.array([0.01 * u, 0, shoulder_z + (u - b.shoulder_std) - 1.1 * head_r])
    upper["skin"].append(_frustum([0, 0, shoulder_z - 0.01 * u], head_c - [0, 0, 0.6 * head_r], 0.026 * u * thick,
                                  0.024 * u * thick, 10))
    _merge(upper, _head(head_c, head_r, b.look, b.child))


def _lay_down(p: Pieces, seat_height: float, look: Look, height: float) -> None:
    """Turn a standing body into one lying face up along local y on a seat of ``seat_height``."""
    # face (+x) up, then the head (+z) toward lie_dir * y; the back rests on the seat
    turn = trimesh.transformations.rotation_matrix(-np.pi / 2, [0, 1, 0])
    turn = trimesh.transformations.rotation_matrix(-look.lie_dir * np.pi / 2, [0, 0, 1]) @ turn
    meshes = [m for ms in p.values() for m in ms]
    _transform(meshes, turn)
    points = np.concatenate([m.vertices[np.unique(m.faces)] for m in meshes])
    lo, hi = points.min(axis=0), points.max(axis=0)
    shift = np.eye(4)
    shift[:3, 3] = [0.0, look.lie_shift * height - (lo[1] + hi[1]) / 2, seat_height + 0.01 * height - lo[2]]
    _transform(meshes, shift)


def _head(c, r: float, look: Look, child: bool) -> Pieces:
    p: Pieces = {"skin": [], "skin_shade": [], "eyes": [], "hair": []}
    radii = np.array([0.95, 0.86, 1.08]) * r
    p["skin"].append(_ellipsoid(c, radii, 2))

    def surface(azimuth: float, elevation: float, k: float = 1.0) -> np.ndarray:
        return c + k * radii * [math.cos(elevation) * math.cos(azimuth), math.cos(elevation) * math.sin(azimuth),
                                math.sin(elevation)]

    eye_az = 0.4 if not child else 0.42
    for s in (-1, 1):
        p["eyes"].append(_ellipsoid(surface(s * eye_az, 0.1, 0.97), (0.07 * r, 0.11 * r, 0.09 * r), 0))
        p["hair"].append(_ellipsoid(surface(s * eye_az, 0.34, 1.0), (0.05 * r, 0.17 * r, 0.04 * r), 0))  # brows
        p["skin_shade"].append(_ellipsoid(c + [-0.05 * r, s * 0.86 * r, -0.05 * r], (0.14 * r, 0.08 * r, 0.26 * r), 0))
    p["skin_shade"].append(_ellipsoid(surface(0, -0.12, 0.97), (0.2 * r, 0.12 * r, 0.24 * r), 1))  # nose
    p["skin_shade"].append(_ellipsoid(surface(0, -0.5, 0.94), (0.08 * r, 0.24 * r, 0.065 * r), 0))  # lips
    p["hair"].extend(_hair(c, radii, look.hair))
    return p


def _hair(c, radii, style: str) -> list[trimesh.Trimesh]:
    r = radii[2] / 1.08
    verts, faces = _unit_cap(style)
    out = [_mesh(verts * r + c, faces)]
    if style == "long":
        out.append(_ellipsoid(c + [-0.45 * r, 0, -0.8 * r], (0.55 * r, 0.92 * r, 1.15 * r), 1))
    elif style == "bun":
        out.append(_ball(c + [-0.7 * r, 0, 0.8 * r], 0.36 * r, 1))
    elif style == "ponytail":
        out.append(_frustum(c + [-0.95 * r, 0, 0.25 * r], c + [-1.25 * r, 0, -1.2 * r], 0.24 * r, 0.09 * r, 8))
    return out


@lru_cache(maxsize=None)
def _unit_cap(style: str) -> tuple[np.ndarray, np.ndarray]:
    """The hair over a head of radius 1 at the origin: the back and top of a slightly rough shell."""
    radii = np.array([0.95, 0.86, 1.08])
    grow = {"crop": 1.03, "curly": 1.2}.get(style, 1.07)
    cap = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    cap.apply_scale(radii * grow)
    rough = np.random.default_rng(zlib.crc32(style.encode())).normal(0, 0.05 if style == "curly" else 0.012,
                                                                     len(cap.vertices))
    cap.vertices = cap.vertices * (1 + rough)[:, None]  # strands: a slightly rough surface
    normal = np.array([-0.544, 0, 0.839])
    origin = radii * [0.85, 0, 0.52] + normal * (0.12 if style == "crop" else 0.0)
    cap = trimesh.intersections.slice_mesh_plane(cap, normal, origin)
    return np.array(cap.vertices), np.array(cap.faces)


# ---------------------------------------------------------------- pets
def pet(shoulder: float, cat: bool, look: Look) -> Pieces:
    """A dog or cat standing on four legs, its coat in two colours (fur and markings) by ``look.coat``."""
    s = shoulder
    p: Pieces = {"fur": [], "marks": [], "eye": []}  # eye: the eyes and the nose
    body_z = 0.8 * s
    half = (0.62 if cat else 0.58) * s
    coat = look.coat
    fine = 3 if coat in ("tabby", "spots") else 2  # stripes and spots need the finer mesh
    body = _ellipsoid([0, 0, body_z], (half, (0.19 if cat else 0.23) * s, (0.2 if cat else 0.25) * s), fine)
    chest = _ellipsoid([0.32 * s, 0, body_z + 0.03 * s], (0.3 * s, (0.2 if cat else 0.24) * s, (0.22 if cat else 0.29) * s), 2)
    rng = np.random.default_rng(zlib.crc32(f"{coat}{cat}".encode()))
    spots = rng.uniform([-half, -0.3 * s, body_z - 0.1 * s], [half, 0.3 * s, body_z + 0.3 * s], (5, 3))

    def marked(points: np.ndarray, part: str) -> np.ndarray:
        x, z = points[:, 0], points[:, 2]
        if coat in ("bicolour", "tuxedo"):
            low = z < body_z - 0.08 * s if part in ("body", "chest") else np.ones(len(points), bool)
            return low | ((x > 0.25 * s) & (z < body_z + 0.05 * s)) if part == "chest" else low
        if coat == "saddle":
            return (z > body_z + 0.12 * s) & (x < 0.35 * s) & (x > -half * 0.8) if part == "body" else np.zeros(len(points), bool)
        if coat == "tabby":
            return (np.sin(x / (0.05 * s)) > 0.55) & (z > body_z - 0.12 * s) if part in ("body", "tail", "legs") else np.zeros(len(points), bool)
        if coat == "spots":
            d = np.linalg.norm(points[:, None, :] - spots[None], axis=2).min(1)
            return d < 0.12 * s if part in ("body", "chest") else np.zeros(len(points), bool)
        return np.zeros(len(points), bool)

    _add_split(p, body, lambda q: marked(q, "body"), "marks", "fur")
    _add_split(p, chest, lambda q: marked(q, "chest"), "marks", "fur")
    leg_r = (0.05 if cat else 0.07) * s
    for fx in (0.38 * s, -0.42 * s):
        for side in (-1, 1):
            top = np.array([fx, side * 0.11 * s, body_z - 0.05 * s])
            hock = top + [(-0.02 if fx > 0 else -0.08) * s, 0, -0.42 * s]
            paw = np.array([fx + 0.01 * s, side * 0.11 * s, 0.04 * s])
            paw_role = "marks" if coat in ("bicolour", "tuxedo") else "fur"
            for a, b, r1, r2 in ((top, hock, leg_r * 1.3, leg_r), (hock, paw, leg_r, leg_r * 0.85)):
                _add_split(p, _frustum(a, b, r1, r2, 10), lambda q: marked(q, "legs"), "marks", "fur")
            p[paw_role].append(_ellipsoid(paw + [0.03 * s, 0, -0.005 * s], (0.07 * s, leg_r * 1.05, 0.035 * s), 1))
    head_c = np.array([half + 0.15 * s, 0, body_z + (0.28 if cat else 0.33) * s])
    neck_r = (0.12 if cat else 0.15) * s
    p["fur"].append(_frustum([half * 0.7, 0, body_z + 0.05 * s], head_c - [0.04 * s, 0, 0.04 * s], neck_r, neck_r * 0.8))
    head_r = (0.16 if cat else 0.17) * s
    p["fur"].append(_ellipsoid(head_c, (head_r, head_r * 0.95, head_r * 0.9), 2))
    muzzle_role = "marks" if coat in ("bicolour", "tuxedo") else "fur"
    if cat:
        p[muzzle_role].append(_ellipsoid(head_c + [0.12 * s, 0, -0.05 * s], (0.07 * s, 0.09 * s, 0.06 * s), 1))
        p["eye"].append(_ball(head_c + [0.19 * s, 0, -0.025 * s], 0.018 * s))
        for side in (-1, 1):
            base = head_c + [-0.01 * s, side * 0.09 * s, 0.1 * s]
            p["fur"].append(_frustum(base, base + [0.01 * s, side * 0.01 * s, 0.13 * s], 0.06 * s, 0.004 * s, 8))
        tail = [np.array([-half * 0.95, 0, body_z + 0.05 * s]), np.array([-half * 1.3, 0, body_z + 0.35 * s]),
                np.array([-half * 1.25, 0, body_z + 0.75 * s])]
        radius = (0.045 * s, 0.04 * s, 0.03 * s)
    else:
        snout_end = head_c + [0.3 * s, 0, -0.07 * s]
        p[muzzle_role].append(_frustum(head_c + [0.06 * s, 0, -0.04 * s], snout_end, 0.1 * s, 0.065 * s, 10))
        p["eye"].append(_ball(snout_end + [0.005 * s, 0, 0.02 * s], 0.04 * s))
        for side in (-1, 1):
            if look.floppy:
                ear = _ellipsoid(head_c + [-0.02 * s, side * 0.15 * s, -0.05 * s], (0.07 * s, 0.03 * s, 0.13 * s), 1)
            else:
                base = head_c + [-0.02 * s, side * 0.1 * s, 0.11 * s]
                ear = _frustum(base, base + [0, 0, 0.14 * s], 0.055 * s, 0.004 * s, 8)
            p["marks" if coat != "solid" else "fur"].append(ear)
        tail = [np.array([-half * 0.95, 0, body_z + 0.08 * s]), np.array([-half * 1.3, 0, body_z + 0.3 * s]),
                np.array([-half * 1.45, 0, body_z + 0.5 * s])]
        radius = (0.06 * s, 0.045 * s, 0.025 * s)
    for side in (-1, 1):
        eye_c = head_c + [head_r * 0.78, side * head_r * 0.45, head_r * 0.3]
        p["eye"].append(_ball(eye_c, (0.03 if cat else 0.028) * s))
    for a, b, r1, r2 in ((tail[0], tail[1], radius[0], radius[1]), (tail[1], tail[2], radius[1], radius[2])):
        _add_split(p, _frustum(a, b, r1, r2, 8), lambda q: marked(q, "tail"), "marks", "fur")
    if coat in ("bicolour", "saddle") and not cat:
        p["marks"].append(_ball(tail[2], radius[2] * 1.3))  # the tail's tip
    return {role: meshes for role, meshes in p.items() if meshes}
