"""The textured look: meshes with UVs at real-world scale, their materials, and the lights.

UVs are box-mapped (each triangle is projected along the axis its normal is closest to)
in metres, then divided by the material's tile size (:mod:`edd_sim.scene.textures`), so one
texel is the same size on every surface: a plank is a plank's width in any room. Room
boxes use world coordinates (planks and tiles run on across the floor); furniture uses
its local frame plus an offset of its own, so two tables do not show the same grain.

Nothing here reads or changes a SceneConfig's labels: the same SceneConfig gives the
same features and scores whichever style draws it, and the style is not part of it.
"""

from __future__ import annotations

import math
import zlib
from collections import OrderedDict
from functools import lru_cache
from pathlib import Path

import numpy as np

from edd_sim.scene.scene_config import Look
from edd_sim.scene.textures import FLOOR_TEXTURES, MATERIALS, VARIANTS, WALL_TEXTURE, load_texture
from edd_sim.errors import EddSimError

STYLES = ("textured", "flat")
DEFAULT_STYLE = "textured"
CREASE = math.cos(math.radians(35))  # faces meeting at more than this are shaded apart (box edges stay sharp)
MIPMAP_LEVELS = 8  # down to 4 or 2 texels: no shimmer where a texture is far away
# Light of the textured look, from the SceneConfig's own lights: less ambient (surfaces read 3-D from the
# key light's shading and shadow) and ceiling lamps as downward spot lights with a soft edge.
AMBIENT_SCALE = 0.75
LAMP_GAIN = 4.0  # a spot light's cone puts the lamp's power on the floor below it
LAMP_CONE = (math.radians(70), math.radians(150))  # inner, outer full angles
# The camera of the textured look (docs/look.md, "Exposure and tone"): a fixed white balance, an exposure and a
# tone curve, set so that the six paper domains' frames have the real datasets' pixel mean and SD per channel.
# A domain's spec may change exposure, white balance and contrast (its ``look:``, carried on the SceneConfig).
WHITE_BALANCE_K = Look().white_balance  # 4300 K: light of this colour temperature draws white; warmer stays warm
EXPOSURE_GAIN = 1.8  # the exposure at --exposure 0, as a factor on every light (the ambient one included)
TONE_GAMMA = 1.6  # the frames' encoding gamma: linear ** (1 / TONE_GAMMA); SAPIEN's camera encodes with 2.2
TONE_PIVOT = 0.5  # the level a look's contrast spreads the tone curve around (encoded 0-1: mid grey)
TONE_VERSION = 2  # of the textured look's white balance, exposure and tone (1: none of them); in the manifest
EXPOSURE_RANGE = (-4.0, 4.0)  # stops (EV) a user may set: each one doubles or halves every light


def check_style(style: str) -> str:
    if style not in STYLES:
        raise EddSimError(f"--style {style!r}: expected one of {', '.join(STYLES)}")
    return style


def check_exposure(exposure, name: str = "--exposure") -> float:
    """``exposure`` (stops) as a float, or a one-line EddSimError naming ``name`` and the allowed range."""
    lo, hi = EXPOSURE_RANGE
    try:
        value = float(exposure)
    except (TypeError, ValueError):
        value = math.nan
    if isinstance(exposure, bool) or not (lo <= value <= hi):
        raise EddSimError(f"{name} {exposure!r}: expected a number of stops from {lo:g} to {hi:g} (0: the default look)")
    return value


def tone_version(style: str) -> int:
    """The version of the look's camera (white balance, exposure, tone) that ``style`` draws with."""
    return TONE_VERSION if style == "textured" else 1


def variant_of(seed: int, name: str) -> int:
    """Which of the texture variants an item of a scene gets (fixed by the scene's seed and the item)."""
    return zlib.crc32(f"{seed}:{name}".encode()) % VARIANTS


def item_offset(seed: int, name: str) -> np.ndarray:
    """A UV offset (tiles) of its own for each item of each scene."""
    h = zlib.crc32(f"offset:{seed}:{name}".encode())
    return np.array([(h & 0xFFFF) / 0xFFFF, (h >> 16) / 0xFFFF], np.float32)


# ---------------------------------------------------------------- geometry
def box_uvs(vertices: np.ndarray, normals: np.ndarray, swap: bool = False) -> np.ndarray:
    """Metres along the two axes across each vertex's normal: (y, x) on tops, (y, z) facing x, (x, z) facing y."""
    axis = np.abs(normals).argmax(1)
    x, y, z = vertices[:, 0], vertices[:, 1], vertices[:, 2]
    u = np.where(axis == 1, x, y)
    v = np.where(axis == 2, x, z)
    uv = np.stack([v, u] if swap else [u, v], 1)
    return uv.astype(np.float32)


@lru_cache(maxsize=None)
def _unit_box() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A box of half size 1: 24 vertices (4 per face, outward normals), 12 triangles."""
    verts, norms, tris = [], [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            n = np.zeros(3)
            n[axis] = sign
            a, b = [i for i in range(3) if i != axis]
            corners = []
            for ca, cb in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                p = np.zeros(3)
                p[axis], p[a], p[b] = sign, ca, cb
                corners.append(p)
            base = len(verts)
            verts += corners
            norms += [n] * 4
            first = [base, base + 1, base + 2, base, base + 2, base + 3]
            if np.dot(np.cross(corners[1] - corners[0], corners[2] - corners[0]), n) < 0:
                first = [base, base + 2, base + 1, base, base + 3, base + 2]
            tris += [first[:3], first[3:]]
    return np.array(verts, np.float32), np.array(tris, np.uint32), np.array(norms, np.float32)


def box_mesh(centre, half) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Vertices (local, around the centre), triangles, normals and world-metre UVs of a box."""
    unit, tris, norms = _unit_box()
    local = unit * np.asarray(half, np.float32)
    return local, tris, norms, box_uvs(local + np.asarray(centre, np.float32), norms)


PART_MESH_VERSION = 1  # of what part_mesh computes from a GLB: bump it when the normals or the UVs change


@lru_cache(maxsize=None)
def part_mesh(path: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A part mesh unwelded, with crease-angle normals and box-mapped UVs in metres (its local frame).

    Cached in this process, and on disk in the mesh cache (``<cache>/meshes/parts``, keyed by the GLB's path,
    size and mtime): most of a textured scene's people are new to a render process, and reading their arrays
    back costs a fraction of parsing the GLB with trimesh (``benchmarks/bench_demo_steps.py``). The arrays are
    the same either way, byte for byte."""
    import hashlib
    import os

    from edd_sim.io import atomic_path
    from edd_sim.resources import cache_dir

    st = os.stat(path)
    key = f"{os.path.realpath(path)}|{st.st_size}|{st.st_mtime_ns}|{PART_MESH_VERSION}"
    stored = cache_dir() / "meshes" / "parts" / f"{hashlib.sha1(key.encode()).hexdigest()[:20]}.npy"
    try:  # one float32 array per mesh: vertices, normals and UVs side by side (the triangles are 0, 1, 2, ...)
        packed = np.load(stored)
        verts, normals, uvs = (np.ascontiguousarray(packed[:, a:b]) for a, b in ((0, 3), (3, 6), (6, 8)))
        return verts, np.arange(len(verts), dtype=np.uint32).reshape(-1, 3), normals, uvs
    except (OSError, ValueError, EOFError):  # not there yet (or not a whole file): compute it
        pass
    verts, tris, normals, uvs = arrays = _part_mesh(path)
    stored.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(stored, ".npy", tidy=False) as tmp:
        np.save(tmp, np.concatenate([verts, normals, uvs], axis=1))
    return arrays


def _glb_mesh(path: str):
    """The GLB ``path`` as trimesh loads it (unprocessed), from :func:`edd_sim.scene.assets.built_mesh`
    (the arrays kept with it, or the file parsed once)."""
    import trimesh

    from edd_sim.scene.assets import built_mesh

    built = built_mesh(path)
    if built is None:
        raise OSError(f"{path}: not a readable mesh; delete the mesh cache ({Path(path).parent}) to rebuild it")
    return trimesh.Trimesh(built[0].astype(np.float64), built[1], process=False)


@lru_cache(maxsize=8192)
def plain_mesh(path: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """A plain part's (vertices, triangles, normals, zero UVs) as SAPIEN's own import of the GLB gives them,
    from the arrays kept with it (:func:`edd_sim.scene.assets.built_mesh`; None where there are none: import
    the file). SAPIEN's importer gives each
    vertex the normal of the last triangle that uses it; so does this, in float32 as it does, so that the
    look is that of the file (``tests/test_look.py``) at a fraction of the cost of importing it.

    Cached in this process (read-only arrays): a render process meets most plain parts again, furniture in
    every scene and about half of the people's (8,427 different ones among 20,204 in 600 demo scenes)."""
    from edd_sim.scene.assets import built_mesh

    built = built_mesh(path)
    if built is None or not len(built[1]):  # an empty mesh (NAO has no dark parts): SAPIEN's file import takes it
        return None
    verts, faces = built
    a, b, c = (verts[faces[:, i]] for i in range(3))
    face_n = np.cross(b - a, c - a)
    face_n /= np.linalg.norm(face_n, axis=1, keepdims=True).astype(np.float32) + np.float32(1e-30)
    normals = np.zeros_like(verts)
    last = np.full(len(verts), -1, np.int64)  # the last triangle that uses each vertex
    np.maximum.at(last, faces.ravel(), np.repeat(np.arange(len(faces)), 3))
    used = last >= 0
    normals[used] = face_n[last[used]]
    arrays = (verts, faces.astype(np.uint32), normals, np.zeros((len(verts), 2), np.float32))
    for array in arrays:
        array.flags.writeable = False
    return arrays


def _part_mesh(path: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    mesh = _glb_mesh(path)
    faces = np.asarray(mesh.faces)
    verts = np.asarray(mesh.vertices, np.float32)[faces].reshape(-1, 3)
    face_n = np.repeat(np.asarray(mesh.face_normals, np.float32), 3, axis=0)
    smooth = np.asarray(mesh.vertex_normals, np.float32)[faces].reshape(-1, 3)
    normals = np.where((np.sum(smooth * face_n, 1) > CREASE)[:, None], smooth, face_n).astype(np.float32)
    tris = np.arange(len(verts), dtype=np.uint32).reshape(-1, 3)
    return verts, tris, normals, box_uvs(verts, face_n)  # the face's axis: one projection per triangle


# ---------------------------------------------------------------- materials
class Materials:
    """RenderMaterials of the textured look, each texture uploaded once per process (least recently used
    dropped past ``limit``)."""

    def __init__(self, sapien, limit: int = 400):
        self._sapien, self._limit = sapien, limit
        self._cache: OrderedDict[tuple, object] = OrderedDict()

    def get(self, material: str, color, variant: int):
        key = (material, tuple(round(float(c), 4) for c in color), variant)
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        spec = MATERIALS[material]
        render = self._sapien.render
        texture = render.RenderTexture2D(load_texture(material, key[1], variant=variant), "R8G8B8A8Unorm",
                                         mipmap_levels=MIPMAP_LEVELS, srgb=True)
        mat = render.RenderMaterial(base_color=[*key[1], 1.0], roughness=spec.roughness, metallic=spec.metallic)
        mat.base_color_texture = texture
        self._cache[key] = mat
        while len(self._cache) > self._limit:
            self._cache.popitem(last=False)
        return mat


def floor_material(room) -> str:
    return FLOOR_TEXTURES[room.floor_material]


def wall_material(room) -> str:
    return WALL_TEXTURE


# ---------------------------------------------------------------- light and camera
def kelvin_to_rgb(kelvin: float) -> tuple[float, float, float]:
    """Approximate colour of a black body (Tanner Helland's fit), normalised to max 1."""
    t = kelvin / 100
    r = 255.0 if t <= 66 else 329.7 * (t - 60) ** -0.1332
    g = 99.47 * math.log(t) - 161.12 if t <= 66 else 288.12 * (t - 60) ** -0.0755
    b = 255.0 if t >= 66 else (0.0 if t <= 19 else 138.52 * math.log(t - 10) - 305.04)
    rgb = np.clip([r, g, b], 0, 255) / 255
    return tuple(float(v) for v in rgb / rgb.max())


def camera_gain(exposure: float = 0.0, look: Look | None = None) -> np.ndarray:
    """What the textured look's camera does to linear light, per channel, as a factor on every light:
    ``EXPOSURE_GAIN * 2 ** (exposure + look.exposure)`` divided by the colour of the look's white balance
    (``WHITE_BALANCE_K`` in the default look). Scaling the lights is the same as scaling the linear picture
    (nothing in a scene glows), and SAPIEN's camera clips only after it."""
    look = look or Look()
    return EXPOSURE_GAIN * 2.0 ** (float(exposure) + look.exposure) / np.asarray(kelvin_to_rgb(look.white_balance))


def textured_ambient(config, exposure: float = 0.0) -> list[float]:
    """The SceneConfig's ambient light as the textured look draws it (its camera's gain, with the
    SceneConfig's look, included)."""
    gain = camera_gain(exposure, config.look)
    return [float(AMBIENT_SCALE * c * g) for c, g in zip(config.lighting.ambient, gain)]


def add_textured_lights(scene, config, *, shadow: bool = True, exposure: float = 0.0, **where) -> list:
    """The SceneConfig's lights (not the ambient: :func:`textured_ambient`) as the textured look draws
    them, its camera's gain (:func:`camera_gain` of ``exposure`` stops and the SceneConfig's look) included
    (the SceneConfig is not changed); ``shadow=False`` leaves the key light's shadow out (to measure its cost); ``where`` goes to
    every ``add_*_light`` call (a ManiSkill scene's ``scene_idxs``)."""
    room = config.room
    gain = camera_gain(exposure, config.look)
    lights = []
    for light in config.lighting.lights:
        color = [float(c * g) for c, g in zip(light.color, gain)]
        if light.kind == "directional":
            lights.append(scene.add_directional_light(list(light.direction), color, shadow=shadow,
                                                      shadow_scale=max(room.width, room.depth),
                                                      shadow_map_size=1024, **where))
        else:
            lights.append(scene.add_spot_light(list(light.position), [0.0, 0.0, -1.0], LAMP_CONE[0], LAMP_CONE[1],
                                               [LAMP_GAIN * c for c in color], shadow=False, **where))
    return lights


@lru_cache(maxsize=32)
def _tone_table(contrast: float = 1.0) -> np.ndarray:
    encoded = (np.arange(256) / 255.0) ** (2.2 / TONE_GAMMA)
    if contrast != 1.0:
        encoded = TONE_PIVOT + contrast * (encoded - TONE_PIVOT)
    return np.clip(encoded * 255 + 0.5, 0, 255).astype(np.uint8)


def tone_map(rgb, contrast: float = 1.0):
    """The textured look's tone curve on a frame as SAPIEN's camera gives it (uint8, encoded with gamma 2.2):
    the same frame encoded with ``TONE_GAMMA``, then every level moved ``contrast`` times as far from
    ``TONE_PIVOT`` (a look's contrast; 1 leaves the curve as it is), clipped to 0-255. Takes a numpy array or
    a torch tensor (a ManiSkill camera's)."""
    table = _tone_table(float(contrast))
    if isinstance(rgb, np.ndarray):
        return table[rgb]
    import torch

    return torch.as_tensor(table, device=rgb.device)[rgb.long()]
