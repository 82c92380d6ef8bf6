"""Off-screen rendering of a SceneConfig in SAPIEN: RGB and the instance map.

A :class:`Renderer` owns one SAPIEN scene and one camera and is reused across
scenes: ``render(config)`` swaps the scene's contents (mesh files are loaded once
per process and then only placed), so building a new scene costs little more than
drawing it. Every social agent is its own SAPIEN entity; the segmentation picture's
entity ids are mapped to instance ids ``k = agent index + 1`` (0 = environment).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from edd_sim.scene.assets import Part, agent_parts, furniture_parts, furniture_recipes, work_circle_part
from edd_sim.constants import AGENT_KINDS
from edd_sim.scene.frame import Frame, InstanceInfo
from edd_sim.scene.scene_config import Camera, SceneConfig
from edd_sim.scene.surfaces import DEFAULT_STYLE, check_exposure, check_style, kelvin_to_rgb, tone_map  # noqa: F401
from edd_sim.scene.figures import agent_look
from edd_sim.errors import EddSimError

FLOOR_ROUGHNESS = {"wood": 0.55, "carpet": 0.95, "tiles": 0.3, "concrete": 0.8}
WALL_THICKNESS = 0.1
BESIDE = 0.6  # metres: a wall this close to the camera is seen edge-on


def parse_size(text: str) -> tuple[int, int]:
    """A command line's WIDTHxHEIGHT as (height, width), the order of every size tuple in edd-sim:
    '256x144' -> (144, 256), with a clear error for anything else."""
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise EddSimError(f"size {text!r}: expected WIDTHxHEIGHT, e.g. 256x144") from None
    if not (16 <= width <= 3840 and 16 <= height <= 2160):
        raise EddSimError(f"size {text!r}: width must be 16-3840 and height 16-2160 pixels")
    return height, width


def walls_beside(room, camera: Camera) -> set[str]:
    """Walls right beside the camera: seen edge-on, so nothing is hung on them."""
    x, y = camera.position[:2]
    gaps = {"south": y, "north": room.depth - y, "west": x, "east": room.width - x}
    return {wall for wall, gap in gaps.items() if gap < BESIDE}


def camera_pose_matrix(camera: Camera) -> np.ndarray:
    """4x4 pose in SAPIEN's camera convention (x forward, y left, z up)."""
    position = np.array(camera.position, float)
    forward = np.array(camera.look_at, float) - position
    forward /= np.linalg.norm(forward)
    left = np.cross([0.0, 0.0, 1.0], forward)
    left /= np.linalg.norm(left)
    up = np.cross(forward, left)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([forward, left, up], axis=1)
    pose[:3, 3] = position
    return pose


def project(camera: Camera, width: int, *, height: int, points: np.ndarray) -> np.ndarray:
    """Pixel coordinates (u, v) and depth of world points Nx3 (depth <= 0 is behind)."""
    pose = camera_pose_matrix(camera)
    local = (np.asarray(points, float) - pose[:3, 3]) @ pose[:3, :3]
    depth = local[:, 0]
    f = height / 2 / math.tan(math.radians(camera.fovy) / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = width / 2 - f * local[:, 1] / depth
        v = height / 2 - f * local[:, 2] / depth
    return np.stack([u, v, depth], axis=1)


@dataclass(frozen=True)
class Item:
    """One thing to put in a SAPIEN scene: a box (floor, walls) or meshes, at (x, y, z, yaw)."""

    name: str
    pose: tuple[float, float, float, float]
    parts: tuple[Part, ...] = ()
    box: tuple | None = None  # (half size, colour, roughness)
    agent: int = -1  # index into config.agents for social agents


def scene_items(config: SceneConfig) -> list[Item]:
    """Everything a SceneConfig puts in the scene, shared by the Renderer and the ManiSkill env."""
    room = config.room
    w, d, h, t = room.width, room.depth, room.height, WALL_THICKNESS
    items = [Item("floor", (w / 2, d / 2, -0.025, 0.0),
                  box=([w / 2 + t, d / 2 + t, 0.025], room.floor_color, FLOOR_ROUGHNESS.get(room.floor_material, 0.7)))]
    for name, centre, half in (
        ("south", (w / 2, -t / 2, h / 2), [w / 2 + t, t / 2, h / 2]),
        ("north", (w / 2, d + t / 2, h / 2), [w / 2 + t, t / 2, h / 2]),
        ("west", (-t / 2, d / 2, h / 2), [t / 2, d / 2, h / 2]),
        ("east", (w + t / 2, d / 2, h / 2), [t / 2, d / 2, h / 2]),
    ):
        items.append(Item(f"wall-{name}", (*centre, 0.0), box=(half, room.wall_color, 0.9)))
    for i, f in enumerate(config.furniture):
        items.append(Item(f"furniture-{i}-{f.kind}", (f.x, f.y, 0.0, f.yaw), tuple(furniture_parts(f))))
    for i, a in enumerate(config.agents):
        items.append(Item(f"agent-{i}-{a.kind}", (a.x, a.y, 0.0, a.yaw), tuple(agent_parts(a, agent_look(config, i))),
                          agent=i))
    robot = config.robot  # the robot's work-area circle on the floor, as in MannersDB's images
    items.append(Item("work-circle", (robot.x, robot.y, 0.002, 0.0), (work_circle_part(config.work_radius),)))
    return items


def semantic_classes() -> tuple[str, ...]:
    """The per-pixel classes of a dense frame: room shell, the work circle, each furniture kind of
    ``assets/recipes.yaml`` (sorted) and each agent kind."""
    return ("floor", "wall", "work-circle", *sorted(furniture_recipes()), *AGENT_KINDS)


def semantic_class(item_name: str) -> int:
    """Index in :func:`semantic_classes` of a :func:`scene_items` item by its name."""
    classes = _semantic_index()
    if item_name.startswith("wall-"):
        return classes["wall"]
    if item_name.startswith(("furniture-", "agent-")):
        return classes[item_name.split("-", 2)[2]]
    return classes[item_name]


@functools.lru_cache(maxsize=1)
def _semantic_index() -> dict[str, int]:
    return {name: i for i, name in enumerate(semantic_classes())}


def yaw_quaternion(yaw: float) -> list[float]:
    """SAPIEN's (w, x, y, z) quaternion of a rotation by ``yaw`` degrees about z."""
    half = math.radians(yaw) / 2
    return [math.cos(half), 0.0, 0.0, math.sin(half)]


def _scaled(mesh: tuple, scale: float) -> tuple:
    """(vertices, triangles, normals, uvs) of a part built at unit size, at ``scale`` (UVs stay in metres)."""
    verts, tris, normals, uvs = mesh
    return (verts, tris, normals, uvs) if scale == 1.0 else (verts * np.float32(scale), tris, normals,
                                                            uvs * np.float32(scale))


def textured_body(sapien, item: Item, *, config: SceneConfig, materials, plain):
    """``item``'s RenderBodyComponent in the textured look: meshes with real-world UVs and the
    procedural materials of ``materials`` (:class:`edd_sim.scene.surfaces.Materials`); parts that
    name no material get ``plain(color, roughness)``, as in the flat look. Shared by the
    stand-alone renderer and the gym envs."""
    from edd_sim.scene.surfaces import (box_mesh, floor_material, item_offset, part_mesh, plain_mesh, variant_of,
                                        wall_material)
    from edd_sim.scene.textures import MATERIALS

    render = sapien.render
    # the room's surfaces come in texture variants; furniture in one per colour, moved by its own UV offset
    variant = variant_of(config.seed, item.name) if item.box is not None else 0
    offset = item_offset(config.seed, item.name)
    body = render.RenderBodyComponent()
    if item.box is not None:
        x, y, z, _ = item.pose
        half, color, roughness = item.box
        material = floor_material(config.room) if item.name == "floor" else wall_material(config.room)
        verts, tris, normals, uvs = box_mesh((x, y, z), half)
        if item.name == "floor" and variant % 2:  # planks run along x or y
            uvs = uvs[:, ::-1]
        shapes = [(verts, tris, normals, uvs, material, color, roughness)]
    else:
        shapes = [(*_scaled(part_mesh(p.mesh), p.scale), p.material, p.color, p.roughness) if p.material else p
                  for p in item.parts]
    for shape in shapes:
        if isinstance(shape, Part):  # no material named: the plain colour, as in the flat look
            arrays, material = plain_mesh(shape.mesh), plain(shape.color, shape.roughness)
            if arrays is None:  # an empty mesh: SAPIEN's import of the file takes it
                mesh = render.RenderShapeTriangleMesh(shape.mesh, [shape.scale] * 3, material)
            else:  # the mesh's arrays, not the file again
                mesh = render.RenderShapeTriangleMesh(*arrays, material)
                mesh.set_scale([shape.scale] * 3)
            body.attach(mesh)
            continue
        verts, tris, normals, uvs, material, color, _ = shape
        uvs = uvs / np.float32(MATERIALS[material].tile) + offset
        body.attach(render.RenderShapeTriangleMesh(verts, tris, normals, np.ascontiguousarray(uvs, np.float32),
                                                   materials.get(material, color, variant)))
    return body


class Renderer:
    """Renders SceneConfigs at one resolution in one style; one per process (or worker).

    ``style="textured"`` (the default) draws surfaces with the procedural materials of
    :mod:`edd_sim.scene.textures` and the light of :func:`edd_sim.scene.surfaces.add_textured_lights`;
    ``style="flat"`` draws every part in its one colour, the frames of edd-sim before textures.
    Both give the same instance, class and depth maps of the same SceneConfig. ``exposure`` (stops,
    :data:`edd_sim.scene.surfaces.EXPOSURE_RANGE`) doubles every light per stop, in either look; the
    textured look's camera (white balance, exposure, tone curve) is in :mod:`edd_sim.scene.surfaces`, and a
    SceneConfig's ``look`` (its domain spec's) changes it for that scene in the textured look only."""

    def __init__(self, width: int = 256, height: int = 144, shader: str = "default", style: str = DEFAULT_STYLE,
                 exposure: float = 0.0):
        import sapien

        self._sapien = sapien
        self.style = check_style(style)
        self.exposure = check_exposure(exposure)
        sapien.render.set_camera_shader_dir(shader)
        self.width, self.height = width, height
        self.scene = sapien.Scene()
        self.camera = self.scene.add_camera("camera", width, height, math.radians(60), 0.05, 60.0)
        self._entities: list = []
        self._lights: list = []
        self._materials: dict[tuple, object] = {}
        self._textured = None
        self.key_shadow = True  # textured look: the key light casts its shadow (False only to measure its cost)
        if style == "textured":
            from edd_sim.scene.surfaces import Materials

            self._textured = Materials(sapien)

    # -- building -------------------------------------------------------
    def _material(self, color, roughness: float, metallic: float = 0.0):
        key = (tuple(round(c, 4) for c in color), roughness, metallic)
        if key not in self._materials:
            self._materials[key] = self._sapien.render.RenderMaterial(
                base_color=[*key[0], 1.0], roughness=roughness, metallic=metallic
            )
        return self._materials[key]

    def _add(self, parts: list[Part], x: float, y: float, z: float, yaw: float, name: str):
        sapien = self._sapien
        body = sapien.render.RenderBodyComponent()
        for part in parts:
            body.attach(sapien.render.RenderShapeTriangleMesh(part.mesh, [part.scale] * 3,
                                                              self._material(part.color, part.roughness)))
        entity = sapien.Entity()
        entity.name = name
        entity.add_component(body)
        entity.set_pose(sapien.Pose([x, y, z], yaw_quaternion(yaw)))
        self.scene.add_entity(entity)
        self._entities.append(entity)
        return entity

    def _add_box(self, centre, half_size, color, roughness: float, name: str):
        builder = self.scene.create_actor_builder()
        builder.add_box_visual(half_size=half_size, material=self._material(color, roughness))
        builder.set_initial_pose(self._sapien.Pose(centre))
        entity = builder.build_static(name=name)
        self._entities.append(entity)
        return entity

    def clear(self) -> None:
        for entity in self._entities:
            self.scene.remove_entity(entity)
        for light in self._lights:
            self.scene.remove_light(light)
        self._entities, self._lights = [], []

    def _add_textured(self, item: Item, config: SceneConfig):
        """One item of the textured look: meshes with real-world UVs and their materials."""
        body = textured_body(self._sapien, item, config=config, materials=self._textured, plain=self._material)
        x, y, z, yaw = item.pose
        entity = self._sapien.Entity()
        entity.name = item.name
        entity.add_component(body)
        entity.set_pose(self._sapien.Pose([x, y, z], yaw_quaternion(yaw)))
        self.scene.add_entity(entity)
        self._entities.append(entity)
        return entity

    def build(self, config: SceneConfig) -> dict[int, int]:
        """Replace the scene's contents with ``config``; returns entity id -> instance id."""
        self.clear()
        if self.style == "textured":
            return self._build_textured(config)
        instance_of: dict[int, int] = {}
        self._semantic = {}
        for item in scene_items(config):
            if item.box is not None:
                half, color, roughness = item.box
                entity = self._add_box(item.pose[:3], half, color, roughness, item.name)
            else:
                entity = self._add(list(item.parts), *item.pose, item.name)
            self._semantic[entity.per_scene_id] = semantic_class(item.name)
            if item.agent >= 0:
                instance_of[entity.per_scene_id] = item.agent + 1
        gain = 2.0 ** self.exposure
        self.scene.set_ambient_light([gain * c for c in config.lighting.ambient])
        w, d = config.room.width, config.room.depth
        for light in config.lighting.lights:
            color = [gain * c for c in light.color]
            if light.kind == "directional":
                self._lights.append(self.scene.add_directional_light(list(light.direction), color, shadow=True,
                                                                     shadow_scale=max(w, d), shadow_map_size=1024))
            else:
                self._lights.append(self.scene.add_point_light(list(light.position), color, shadow=False))
        self._place_camera(config)
        return instance_of

    def _build_textured(self, config: SceneConfig) -> dict[int, int]:
        from edd_sim.scene.surfaces import add_textured_lights, textured_ambient

        instance_of: dict[int, int] = {}
        self._semantic = {}
        for item in scene_items(config):
            entity = self._add_textured(item, config)
            self._semantic[entity.per_scene_id] = semantic_class(item.name)
            if item.agent >= 0:
                instance_of[entity.per_scene_id] = item.agent + 1
        self.scene.set_ambient_light(textured_ambient(config, self.exposure))
        self._lights = add_textured_lights(self.scene, config, shadow=self.key_shadow, exposure=self.exposure)
        self._place_camera(config)
        return instance_of

    def _place_camera(self, config: SceneConfig) -> None:
        self.camera.set_fovy(math.radians(config.camera.fovy))
        self.camera.entity.set_pose(self._sapien.Pose(camera_pose_matrix(config.camera)))

    # -- drawing --------------------------------------------------------
    def render(self, config: SceneConfig) -> Frame:
        instance_of = self.build(config)
        return self.draw(config, instance_of)

    def draw(self, config: SceneConfig, instance_of: dict[int, int], dense: bool = False) -> Frame:
        """The frame; ``dense`` adds the per-pixel class map and depth (simulator-only supervision)."""
        self.scene.update_render()
        self.camera.take_picture()
        color = self.camera.get_picture("Color")
        rgb = np.clip(color[..., :3] * 255 + 0.5, 0, 255).astype(np.uint8)
        if self.style == "textured":
            rgb = tone_map(rgb, config.look.contrast)
        entity_ids = self.camera.get_picture("Segmentation")[..., 1]
        lookup = np.zeros(max(int(entity_ids.max()), max(instance_of, default=0)) + 1, np.int32)
        for entity_id, k in instance_of.items():
            lookup[entity_id] = k
        instances = lookup[entity_ids]
        counts = np.bincount(instances.ravel(), minlength=len(config.agents) + 1)
        table = {i + 1: InstanceInfo(a.kind, i, int(counts[i + 1])) for i, a in enumerate(config.agents)}
        if not dense:
            return Frame(rgb=rgb, instances=instances, table=table)
        classes = np.zeros_like(lookup, dtype=np.uint8)  # 0 (floor) where nothing was built: never hit inside a room
        for entity_id, c in self._semantic.items():
            if entity_id < len(classes):
                classes[entity_id] = c
        depth = -self.camera.get_picture("Position")[..., 2]  # OpenGL camera space: the camera looks down -z
        return Frame(rgb=rgb, instances=instances, table=table, semantic=classes[entity_ids],
                     depth=depth.astype(np.float32))


def render(config: SceneConfig, *, width: int = 256, height: int = 144, style: str = DEFAULT_STYLE,
           exposure: float = 0.0) -> Frame:
    """Render one scene with a fresh SAPIEN renderer (use :class:`Renderer` for many scenes).

    Args:
        config: The scene (:func:`edd_sim.sample_scene`).
        width: Image width in pixels.
        height: Image height in pixels.
        style: The look: ``textured`` (the default) or ``flat`` (untextured colours).
        exposure: Stops brighter (> 0) or darker (< 0) than the look's own, -4 to 4.

    Returns:
        A :class:`Frame`: ``rgb`` (uint8 H x W x 3), ``instances`` (int32 H x W; 0 is the
        environment, k > 0 the k-th social agent) and the table of instances.
    """
    return Renderer(width, height, style=style, exposure=exposure).render(config)


