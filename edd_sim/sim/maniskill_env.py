"""A ManiSkill env that builds a SceneConfig: ``gymnasium.make("EDDSocialScene-v1", ...)``.

The env puts the generator inside a gymnasium loop: each ``reset`` can take a new
scene (``options={"config": SceneConfig, "reconfigure": True}``) or sample one from a
domain spec (``options={"domain": "Home", "seed": 3, "reconfigure": True}``), and the
observation is the elevated camera's RGB and segmentation. The scene is built from the
same :func:`edd_sim.scene.render.scene_items` as the stand-alone renderer, so both show the
same room; on a GPU, ManiSkill's batched rendering applies.

On the CPU use ``sim_backend="physx_cpu", render_backend="cpu"`` (one env at a time).
``style="textured"`` (the default) or ``"flat"`` draws the look of ``edd-sim generate --style``, and
``exposure`` (stops, -4 to 4) that of ``--exposure``.
There is no robot to control (``robot_uids="none"``): the Pepper-like robot is a
static social agent like the others, and actions are ignored. For a robot that moves
and a reward, see ``EDDSocialWalk-v1`` (:mod:`edd_sim.sim.social_env`), which builds its
scenes with this module's :func:`build_actors`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import sapien
import torch
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose

from edd_sim.scene.render import Item, camera_pose_matrix, scene_items, textured_body, yaw_quaternion
from edd_sim.scene.sampling import sample_scene
from edd_sim.scene.scene_config import SceneConfig
from edd_sim.scene.spec import get_spec
from edd_sim.scene.surfaces import (DEFAULT_STYLE, Materials, add_textured_lights, check_exposure, check_style,
                                    textured_ambient, tone_map)

ENV_ID = "EDDSocialScene-v1"


def build_actors(scene, config: SceneConfig, *, suffix: str = "", scene_idxs: list[int] | None = None,
                 kinematic: Callable[[Item], bool] = lambda item: False, style: str = DEFAULT_STYLE,
                 textures: Materials | None = None) -> list[tuple[Item, object]]:
    """Every :func:`scene_items` item of ``config`` as a ManiSkill actor: ``[(item, actor)]``.

    Static unless ``kinematic(item)``; ``scene_idxs`` puts them in some parallel scenes only. In the
    textured look each actor's entities get the stand-alone renderer's render body
    (:func:`edd_sim.scene.render.textured_body`, textures from ``textures``, uploaded once per process
    when it is kept between calls); in the flat look the builder's own visuals."""
    textured = check_style(style) == "textured"
    textures = textures or (Materials(sapien) if textured else None)
    materials: dict[tuple, sapien.render.RenderMaterial] = {}

    def material(color, roughness):
        key = (tuple(color), roughness)
        if key not in materials:
            materials[key] = sapien.render.RenderMaterial(base_color=[*color, 1.0], roughness=roughness)
        return materials[key]

    built = []
    for item in scene_items(config):
        builder = scene.create_actor_builder()
        if item.box is not None and not textured:
            half, color, roughness = item.box
            builder.add_box_visual(half_size=half, material=material(color, roughness))
        for part in item.parts if not textured else ():
            builder.add_visual_from_file(part.mesh, scale=[part.scale] * 3, material=material(part.color, part.roughness))
        x, y, z, yaw = item.pose
        builder.initial_pose = sapien.Pose([x, y, z], yaw_quaternion(yaw))
        if scene_idxs is not None:
            builder.set_scene_idxs(scene_idxs)
        name = item.name + suffix
        actor = builder.build_kinematic(name=name) if kinematic(item) else builder.build_static(name=name)
        if textured:  # one entity per parallel scene that holds the actor
            for entity in actor._objs:
                entity.add_component(textured_body(sapien, item, config=config, materials=textures, plain=material))
        built.append((item, actor))
    return built


def set_ambient(scene, config: SceneConfig, *, style: str = DEFAULT_STYLE, exposure: float = 0.0) -> None:
    """``config``'s ambient light in ``style``, ``exposure`` stops brighter (ManiSkill shares it between
    parallel scenes)."""
    scene.set_ambient_light(textured_ambient(config, exposure) if check_style(style) == "textured"
                            else [2.0 ** exposure * c for c in config.lighting.ambient])


def add_lights(scene, config: SceneConfig, *, scene_idxs: list[int] | None = None, style: str = DEFAULT_STYLE,
               exposure: float = 0.0) -> None:
    """``config``'s lights in ``style``, ``exposure`` stops brighter (not the ambient light: :func:`set_ambient`),
    as :class:`edd_sim.scene.render.Renderer` draws them."""
    if check_style(style) == "textured":
        add_textured_lights(scene, config, scene_idxs=scene_idxs, exposure=exposure)
        return
    room, gain = config.room, 2.0 ** exposure
    for light in config.lighting.lights:
        color = [gain * c for c in light.color]
        if light.kind == "directional":
            scene.add_directional_light(list(light.direction), color, shadow=True,
                                        shadow_scale=max(room.width, room.depth), shadow_map_size=1024,
                                        scene_idxs=scene_idxs)
        else:
            scene.add_point_light(list(light.position), color, scene_idxs=scene_idxs)


def tone_frames(rgb, configs: list[SceneConfig]):
    """A batch of camera frames (one per parallel scene, torch) through the textured look's tone curve,
    each with its SceneConfig's contrast."""
    contrasts = {c.look.contrast for c in configs}
    if len(contrasts) == 1:
        return tone_map(rgb, contrasts.pop())
    return torch.stack([tone_map(rgb[i], c.look.contrast) for i, c in enumerate(configs)])


def instance_lookup(instance_of: dict[int, int]) -> np.ndarray:
    """Actor id -> instance id table (0 = environment)."""
    table = np.zeros(max(instance_of, default=0) + 1, np.int32)
    for actor_id, k in instance_of.items():
        table[actor_id] = k
    return table


def to_instances(lookup: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """ManiSkill's per-actor segmentation ids -> edd-sim instance ids (ids past the table are environment)."""
    ids = np.asarray(ids).astype(np.int64)
    inside = (ids >= 0) & (ids < len(lookup))
    return np.where(inside, lookup[np.clip(ids, 0, len(lookup) - 1)], 0).astype(np.int32)


def camera_config(configs: list[SceneConfig], width: int, height: int) -> CameraConfig:
    """The elevated camera of each parallel scene (one field of view for all: the first scene's)."""
    poses = [sapien.Pose(camera_pose_matrix(c.camera)) for c in configs]
    pose = poses[0] if len(poses) == 1 else Pose.create_from_pq([p.p for p in poses], [p.q for p in poses])
    return CameraConfig("camera", pose, width, height, fov=math.radians(configs[0].camera.fovy), near=0.05, far=60.0,
                        shader_pack="default")


@register_env(ENV_ID, max_episode_steps=1)
class EDDSocialSceneEnv(BaseEnv):
    SUPPORTED_ROBOTS = ["none"]

    def __init__(self, *args, config: SceneConfig | None = None, domain: str = "Home", seed: int = 0,
                 width: int = 256, height: int = 144, style: str = DEFAULT_STYLE, exposure: float = 0.0, **kwargs):
        self.style = check_style(style)
        self.exposure = check_exposure(exposure, "exposure")
        self.config = config or sample_scene(get_spec(domain), seed)
        self.width, self.height = width, height
        self._textures = None  # the textured look's materials, made once the render device exists
        self.instance_of: dict[int, int] = {}
        kwargs.setdefault("robot_uids", "none")
        super().__init__(*args, **kwargs)

    # -- scene ------------------------------------------------------------
    def _reconfigure(self, options=dict()):  # noqa: B006 - ManiSkill's signature
        if "config" in options:
            self.config = options["config"]
        elif "domain" in options:
            self.config = sample_scene(get_spec(options["domain"]), int(options.get("seed", 0)))
        super()._reconfigure(options)

    def _load_scene(self, options: dict) -> None:
        if self.style == "textured" and self._textures is None:
            self._textures = Materials(sapien)
        built = build_actors(self.scene, self.config, style=self.style, textures=self._textures)
        self.instance_of = {int(actor.per_scene_id[0]): item.agent + 1 for item, actor in built if item.agent >= 0}

    def _load_lighting(self, options: dict) -> None:
        set_ambient(self.scene, self.config, style=self.style, exposure=self.exposure)
        add_lights(self.scene, self.config, style=self.style, exposure=self.exposure)

    @property
    def _default_sensor_configs(self):
        return [camera_config([self.config], self.width, self.height)]

    @property
    def _default_human_render_camera_configs(self):
        return self._default_sensor_configs

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict) -> None:
        pass  # the scene is static: everything is placed when it is built

    # -- observations without a controllable robot -------------------------
    def _get_obs_sensor_data(self, apply_texture_transforms: bool = True) -> dict:
        """The camera's data, its RGB through the textured look's tone curve where it draws that look."""
        data = super()._get_obs_sensor_data(apply_texture_transforms)
        if self.style == "textured":
            for sensor in data.values():
                if "rgb" in sensor:
                    sensor["rgb"] = tone_frames(sensor["rgb"], [self.config])
        return data

    def _get_obs_agent(self):
        return dict()

    def get_state_dict(self):
        return self.scene.get_sim_state()

    def evaluate(self):
        return dict()

    def compute_dense_reward(self, obs, action, info):
        return torch.zeros(self.num_envs, device=self.device)

    def compute_normalized_dense_reward(self, obs, action, info):
        return self.compute_dense_reward(obs, action, info)

    # -- frames -------------------------------------------------------------
    def instance_map(self, segmentation: np.ndarray) -> np.ndarray:
        """ManiSkill's per-actor segmentation ids -> edd-sim instance ids (0 = environment)."""
        return to_instances(instance_lookup(self.instance_of), segmentation)
