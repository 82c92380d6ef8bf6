"""A ManiSkill env that builds a SceneConfig: ``gymnasium.make("EDDSocialScene-v1", ...)``.

The env puts the generator inside a gymnasium loop: each ``reset`` can take a new
scene (``options={"config": SceneConfig, "reconfigure": True}``) or sample one from a
domain spec (``options={"domain": "Home", "seed": 3, "reconfigure": True}``), and the
observation is the elevated camera's RGB and segmentation. The scene is built from the
same :func:`edd_sim.render.scene_items` as the stand-alone renderer, so both show the
same room; on a GPU, ManiSkill's batched rendering applies.

On the CPU use ``sim_backend="physx_cpu", render_backend="cpu"`` (one env at a time).
There is no robot to control (``robot_uids="none"``): the Pepper-like robot is a
static social agent like the others, and actions are ignored.
"""

from __future__ import annotations

import math

import numpy as np
import sapien
import torch
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils.registration import register_env

from .render import camera_pose_matrix, scene_items, yaw_quaternion
from .sampling import sample_scene
from .scene_config import SceneConfig
from .spec import get_spec

ENV_ID = "EDDSocialScene-v1"


@register_env(ENV_ID, max_episode_steps=1)
class EDDSocialSceneEnv(BaseEnv):
    SUPPORTED_ROBOTS = ["none"]

    def __init__(self, *args, config: SceneConfig | None = None, domain: str = "Home", seed: int = 0,
                 width: int = 256, height: int = 144, **kwargs):
        self.config = config or sample_scene(get_spec(domain), seed)
        self.width, self.height = width, height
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
        self.instance_of = {}
        materials: dict[tuple, sapien.render.RenderMaterial] = {}

        def material(color, roughness):
            key = (tuple(color), roughness)
            if key not in materials:
                materials[key] = sapien.render.RenderMaterial(base_color=[*color, 1.0], roughness=roughness)
            return materials[key]

        for item in scene_items(self.config):
            builder = self.scene.create_actor_builder()
            if item.box is not None:
                half, color, roughness = item.box
                builder.add_box_visual(half_size=half, material=material(color, roughness))
            for part in item.parts:
                builder.add_visual_from_file(part.mesh, material=material(part.color, part.roughness))
            x, y, z, yaw = item.pose
            builder.initial_pose = sapien.Pose([x, y, z], yaw_quaternion(yaw))
            actor = builder.build_static(name=item.name)
            if item.agent >= 0:
                self.instance_of[int(actor.per_scene_id[0])] = item.agent + 1

    def _load_lighting(self, options: dict) -> None:
        lighting, room = self.config.lighting, self.config.room
        self.scene.set_ambient_light(list(lighting.ambient))
        for light in lighting.lights:
            if light.kind == "directional":
                self.scene.add_directional_light(list(light.direction), list(light.color), shadow=True,
                                                 shadow_scale=max(room.width, room.depth), shadow_map_size=1024)
            else:
                self.scene.add_point_light(list(light.position), list(light.color))

    @property
    def _default_sensor_configs(self):
        camera = self.config.camera
        return [CameraConfig("camera", sapien.Pose(camera_pose_matrix(camera)), self.width, self.height,
                             fov=math.radians(camera.fovy), near=0.05, far=60.0, shader_pack="default")]

    @property
    def _default_human_render_camera_configs(self):
        return self._default_sensor_configs

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict) -> None:
        pass  # the scene is static: everything is placed when it is built

    # -- observations without a controllable robot -------------------------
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
        lookup = np.zeros(max(int(segmentation.max()), max(self.instance_of, default=0)) + 1, np.int32)
        for actor_id, k in self.instance_of.items():
            lookup[actor_id] = k
        return lookup[segmentation]
