"""The robot walks a scene and social appropriateness is the reward: ``gym.make("EDDSocialWalk-v1")``.

Two registered ids, one env class (:class:`SocialWalkEnv`, a ManiSkill ``BaseEnv``):

* ``EDDSocialWalk-v1`` — a plain gymnasium env (numpy, one env, ManiSkill's own
  ``CPUGymWrapper`` around the env): ``gymnasium.utils.env_checker.check_env`` passes on
  what ``gym.make`` returns. Defaults: ``sim_backend="physx_cpu", render_backend="cpu"``,
  ``obs_mode="rgb+segmentation"``, 50 steps an episode (``max_episode_steps=`` changes it).
* ``EDDSocialWalkBatched-v1`` — ManiSkill's convention (batched torch tensors); the way to
  ``num_envs > 1``, which ManiSkill only allows on GPU physics (``sim_backend="physx_cuda"``):
  its CPU backend raises for more than one env in a process (use gymnasium's
  ``AsyncVectorEnv`` of ``EDDSocialWalk-v1`` there). Each parallel env holds its own scene.

**Actions.** The robot's base: ``control="delta"`` (default) is ego-centric,
``[-1, 1]^3`` = (forward, left, turn) scaled by ``max_step`` metres and ``max_turn``
degrees, as ManiSkill's base velocity controller reads its action over one control step;
``control="pose"`` is a target pose, ``[0, 1]^3`` = (x / room width, y / room depth,
yaw / 360). Either way the robot goes straight towards the target and stops before it
touches a wall, solid furniture, another agent or the floor under the camera
(:mod:`edd_sim.sim.base_motion`; ``info["blocked"]``). With ``intent=None`` the action is a
``Dict(base=..., intent=Discrete(9))`` and the robot also says which of the nine actions
it means to do; with ``intent="Carry Drinks"`` (a name or index) the action is the base
alone and the intended action is fixed. An action outside the space raises
:class:`SocialEnvError`.

**Why the base is moved kinematically.** ManiSkill's controllers (``PDBaseVelController``
and the like) drive the joints of a robot loaded from URDF/MJCF as a ManiSkill agent.
The project's robots (Pepper-, NAO-, PR2-like) are static meshes built from recipes
(:mod:`edd_sim.scene.assets`) with no joints, and the scene's furniture and people have no
collision shapes: what may collide is decided on shapely footprints, as the sampler
decides it. So the env runs with ``robot_uids="none"``, builds the robot as a kinematic
actor and sets its pose after the footprint check — no physics step is needed in a
static room. Everything else (scene building, sensors, batching, registration,
rendering) is ManiSkill's.

**Observations.** A dict: ``state`` (float32: the 29 MannersDB features of
:func:`edd_sim.labels.features.scene_features` in CSV order, then the robot's x, y and yaw),
and with ``obs_mode`` ``rgb`` / ``segmentation`` / ``rgb+segmentation`` the elevated
camera's ``rgb`` (uint8 HxWx3) and ``segmentation``, the instance map with the project's
ids (int32 HxW, ``k = agent index + 1``, 0 = environment). ``obs_mode="state"`` renders
nothing (unless a model gives the reward).
``style`` (``textured`` | ``flat``) and ``exposure`` (stops, -4 to 4) draw the look of
``edd-sim generate --style / --exposure``; each scene's own look (its spec's ``look:``) applies too.

**Reward and info.** After every move the features are recomputed from the robot's new
pose; ``info["expected"]`` holds the norm model's expected 1-5 scores of all nine
actions with the domain's modifiers (what ``generate`` writes as ``expected``), and the
reward is the intended action's score. With ``model=RUN`` the reward is instead a trained
EDD run's prediction on the rendered frame (``info["predicted"]``; :class:`RunScorer`).

**Episodes.** ``reset(seed=s)`` samples scene ``s`` of the env's domain (under ``shift`` at
``severity`` when given); ``options`` may change ``domain``, ``shift``, ``severity``
(they stay for later resets), give a ``config`` (a SceneConfig) or a start
``robot_pose`` (x, y, yaw). Without a seed, ManiSkill's seeded episode RNG picks one.
"""

from __future__ import annotations


import gymnasium as gym
import numpy as np
import sapien
import torch
from gymnasium import spaces
from gymnasium.vector.utils import batch_space
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.actor import Actor
from mani_skill.utils.structs.pose import Pose

from edd_sim.labels.norm_model import norm_scores
from edd_sim.sim.appropriateness import RunScorer, ScorerError, action_index
from edd_sim.sim.base_motion import Footprints, ego_target, with_robot_pose
from edd_sim.constants import ACTIONS, MANNERSDB_FEATURES
from edd_sim.labels.features import scene_features
from edd_sim.scene.surfaces import DEFAULT_STYLE, Materials, check_exposure, check_style
from edd_sim.sim.maniskill_env import (add_lights, build_actors, camera_config, instance_lookup, set_ambient,
                                       to_instances, tone_frames)
from edd_sim.scene.render import Item, yaw_quaternion
from edd_sim.scene.sampling import SamplingError, sample_scene
from edd_sim.scene.scene_config import SceneConfig
from edd_sim.scene.spec import SpecError, get_spec
from edd_sim.errors import EddSimError

ENV_ID = "EDDSocialWalk-v1"
BATCHED_ID = "EDDSocialWalkBatched-v1"
EPISODE_STEPS = 50
CONTROLS = ("delta", "pose")
STATE_SIZE = len(MANNERSDB_FEATURES) + 3
MAX_INSTANCE = 255  # more agents than any spec allows
RESAMPLE_ATTEMPTS = 10


class SocialEnvError(EddSimError):
    """Bad input to the walking env: the message names what is wrong and what is allowed."""


def _check_choice(name: str, value, allowed) -> None:
    if value not in allowed:
        raise SocialEnvError(f"{name} {value!r}: allowed: {', '.join(map(str, allowed))}")


def pick_scene(domain: str, seed: int, *, shift: str | None = None, severity: int = 3):
    """(SceneConfig, DomainSpec labelling it) for ``seed`` of ``domain``, shifted when asked.

    A seed whose scene cannot be sampled is replaced by derived seeds (as shifted sets do)."""
    from edd_sim.probe.shifts import derived_seed, shifted_scene

    if shift:
        return shifted_scene(domain, int(seed), shift=shift, severity=severity)
    spec = get_spec(domain)
    for attempt in range(RESAMPLE_ATTEMPTS + 1):
        try:
            return sample_scene(spec, int(seed) if attempt == 0 else derived_seed(seed, "walk", attempt)), spec
        except SamplingError:
            if attempt == RESAMPLE_ATTEMPTS:
                raise


def check_scene_request(domain: str, shift: str | None, severity: int) -> None:
    """Unknown domains, shifts and severities fail here, with SpecError / ShiftError (ValueErrors)."""
    from edd_sim.probe.shifts import get_shift

    get_spec(domain)
    if shift:
        get_shift(shift).check_severity(severity)


@register_env(BATCHED_ID, max_episode_steps=EPISODE_STEPS)
class SocialWalkEnv(BaseEnv):
    SUPPORTED_ROBOTS = ["none"]
    SUPPORTED_OBS_MODES = ("rgb+segmentation", "rgb", "segmentation", "state")
    SUPPORTED_REWARD_MODES = ("dense", "normalized_dense", "none")
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}  # no display here: ManiSkill's "human" viewer needs one

    def __init__(self, *args, domain: str = "Home", shift: str | None = None, severity: int = 3,
                 config: SceneConfig | None = None, width: int = 256, height: int = 144, control: str = "delta",
                 intent: str | int | None = None, model: str | None = None, fold: int = 0, max_step: float = 0.25,
                 max_turn: float = 30.0, style: str = DEFAULT_STYLE, exposure: float = 0.0, **kwargs):
        check_scene_request(domain, shift, severity)
        self.style = check_style(style)
        self.exposure = check_exposure(exposure, "exposure")
        self._textures = None  # the textured look's materials, made once the render device exists
        _check_choice("control", control, CONTROLS)
        obs_mode = kwargs.get("obs_mode") or self.SUPPORTED_OBS_MODES[0]
        _check_choice("obs_mode", obs_mode, self.SUPPORTED_OBS_MODES)
        if not all(isinstance(v, int) and lo <= v <= hi for v, lo, hi in ((width, 16, 3840), (height, 16, 2160))):
            raise SocialEnvError(f"size {width!r}x{height!r}: width must be an integer 16-3840 and height 16-2160 pixels")
        if not (max_step > 0 and max_turn >= 0):
            raise SocialEnvError(f"max_step {max_step!r} / max_turn {max_turn!r}: max_step must be > 0 m, "
                                 "max_turn >= 0 degrees")
        self.domain, self.shift, self.severity = domain, shift, severity
        self._fixed_config = config
        self.width, self.height, self.control = width, height, control
        self.fixed_intent = None if intent is None else action_index(intent)
        self.max_step, self.max_turn = float(max_step), float(max_turn)
        self.scorer = RunScorer(model, fold) if model else None
        self.configs: list[SceneConfig] = []
        self.specs: list = []
        self.footprints: list[Footprints] = []
        self.starts: list[tuple[float, float, float]] = []
        self.poses = np.zeros((0, 3))
        self._lookups: list[np.ndarray] = []
        self._frame_cache: tuple[int, dict] | None = None
        self._version = 0
        n = int(kwargs.get("num_envs", 1))
        self._intent = torch.full((n,), self.fixed_intent or 0, dtype=torch.int64)
        self._blocked = torch.zeros(n, dtype=torch.bool)
        kwargs.setdefault("robot_uids", "none")
        kwargs.setdefault("reconfiguration_freq", 1)  # every reset builds its scene
        super().__init__(*args, **kwargs)
        self.single_action_space = self._action_space()
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._orig_single_action_space = self.single_action_space

    # -- spaces -------------------------------------------------------------
    def _action_space(self) -> spaces.Space:
        low = -1.0 if self.control == "delta" else 0.0
        base = spaces.Box(low, 1.0, (3,), np.float32)
        return base if self.fixed_intent is not None else spaces.Dict({"base": base, "intent": spaces.Discrete(len(ACTIONS))})

    @property
    def single_observation_space(self) -> spaces.Dict:
        parts = {"state": spaces.Box(0.0, 1000.0, (STATE_SIZE,), np.float32)}
        visual = self.obs_mode_struct.visual
        if visual.rgb:
            parts["rgb"] = spaces.Box(0, 255, (self.height, self.width, 3), np.uint8)
        if visual.segmentation:
            parts["segmentation"] = spaces.Box(0, MAX_INSTANCE, (self.height, self.width), np.int32)
        return spaces.Dict(parts)

    @property
    def observation_space(self) -> spaces.Space:
        return batch_space(self.single_observation_space, self.num_envs)

    # -- scenes -------------------------------------------------------------
    def reset(self, seed=None, options=None):
        if seed is not None:  # gymnasium's own RNG too (ManiSkill keeps its own): check_env asks for it
            gym.Env.reset(self, seed=int(np.ravel(seed)[0]))
        return super().reset(seed=seed, options=options)

    def _reconfigure(self, options=dict()):  # noqa: B006 - ManiSkill's signature
        domain = options.get("domain", self.domain)
        shift = options.get("shift", self.shift)
        severity = options.get("severity", self.severity)
        check_scene_request(domain, shift, severity)
        self.domain, self.shift, self.severity = domain, shift, severity
        config = options.get("config", self._fixed_config)
        if config is not None:
            if not isinstance(config, SceneConfig):
                raise SocialEnvError(f"config: expected a SceneConfig, got {type(config).__name__}")
            self.configs = [config] * self.num_envs
            self.specs = [get_spec(config.domain)] * self.num_envs
        else:
            seeds = [int(options["seed"])] * self.num_envs if "seed" in options else [int(s) for s in self._episode_seed]
            picked = [pick_scene(domain, s, shift=shift, severity=severity) for s in seeds]
            self.configs, self.specs = [c for c, _ in picked], [s for _, s in picked]
        self.footprints = [Footprints(c) for c in self.configs]
        self.starts = [self._start_pose(i, options.get("robot_pose")) for i in range(self.num_envs)]
        super()._reconfigure(options)

    def _start_pose(self, i: int, pose) -> tuple[float, float, float]:
        robot = self.configs[i].robot
        if pose is None:
            return robot.x, robot.y, robot.yaw
        try:
            x, y, yaw = (float(v) for v in pose)
        except (TypeError, ValueError):
            raise SocialEnvError(f"robot_pose {pose!r}: expected (x, y, yaw) in metres and degrees") from None
        if not self.footprints[i].free(x, y):
            raise SocialEnvError(f"robot_pose {pose!r}: the robot does not fit there (walls, furniture, agents); "
                                 "allowed: a free floor point of the room")
        return x, y, yaw % 360

    def look(self) -> str:
        """The style the scenes are drawn in: the env's, or a style shift's (``flat-look``)."""
        from edd_sim.probe.shifts import get_shift

        shift = get_shift(self.shift) if self.shift else None
        if shift is not None and shift.level == "render" and self.severity > 0:
            return check_style(shift.params["style"])
        return self.style

    def _load_scene(self, options: dict) -> None:
        robots, circles, self._lookups = [], [], []
        style = self.look()
        if style == "textured" and self._textures is None:
            self._textures = Materials(sapien)
        for i, config in enumerate(self.configs):
            several = self.num_envs > 1
            built = build_actors(self.scene, config, suffix=f"-env{i}" if several else "",
                                 scene_idxs=[i] if several else None,
                                 kinematic=_moves, style=style, textures=self._textures)
            self._lookups.append(instance_lookup({int(actor.per_scene_id[0]): item.agent + 1
                                                  for item, actor in built if item.agent >= 0}))
            robots += [actor for item, actor in built if item.agent == 0]
            circles += [actor for item, actor in built if item.name == "work-circle"]
        self.robot = robots[0] if len(robots) == 1 else Actor.merge(robots, name="robot")
        self.work_circle = circles[0] if len(circles) == 1 else Actor.merge(circles, name="work-circle")

    def _load_lighting(self, options: dict) -> None:
        # ManiSkill's ambient light is one for all parallel scenes: the first scene's
        style = self.look()
        set_ambient(self.scene, self.configs[0], style=style, exposure=self.exposure)
        for i, config in enumerate(self.configs):
            add_lights(self.scene, config, scene_idxs=[i] if self.num_envs > 1 else None, style=style,
                       exposure=self.exposure)

    @property
    def _default_sensor_configs(self):
        return [camera_config(self.configs, self.width, self.height)]

    @property
    def _default_human_render_camera_configs(self):
        return self._default_sensor_configs

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict) -> None:
        poses = self.poses if len(self.poses) == self.num_envs else np.array(self.starts, float)
        for i in env_idx.tolist():
            poses[i] = self.starts[i]
        self._place(poses)
        self._blocked = torch.zeros(self.num_envs, dtype=torch.bool)
        if self.fixed_intent is None:
            self._intent = torch.zeros(self.num_envs, dtype=torch.int64)

    # -- moving -------------------------------------------------------------
    def _place(self, poses: np.ndarray) -> None:
        self.poses = np.asarray(poses, float).copy()
        self.configs = [with_robot_pose(c, tuple(p)) for c, p in zip(self.configs, self.poses)]
        q = torch.tensor([yaw_quaternion(yaw) for yaw in self.poses[:, 2]], dtype=torch.float32)
        xy = torch.tensor(self.poses[:, :2], dtype=torch.float32)
        zeros = torch.zeros((self.num_envs, 1))
        self.robot.set_pose(Pose.create_from_pq(torch.cat([xy, zeros], 1), q))
        flat = torch.tensor([[1.0, 0.0, 0.0, 0.0]]).repeat(self.num_envs, 1)
        self.work_circle.set_pose(Pose.create_from_pq(torch.cat([xy, zeros + 0.002], 1), flat))
        if self.gpu_sim_enabled:
            self.scene._gpu_apply_all()
            self.scene._gpu_fetch_all()
        self._version += 1

    def _step_action(self, action):
        base, intent = self._parse_action(action)
        targets, blocked = [], []
        for i in range(self.num_envs):
            move = self.footprints[i].move(tuple(self.poses[i]), self._target(i, base[i]))
            targets.append(move.pose)
            blocked.append(move.blocked)
        self._place(np.array(targets, float))
        self._blocked = torch.tensor(blocked)
        if intent is not None:
            self._intent = torch.as_tensor(intent, dtype=torch.int64)
        return action

    def _target(self, i: int, a: np.ndarray) -> tuple[float, float, float]:
        if self.control == "delta":
            return ego_target(tuple(self.poses[i]), a[0] * self.max_step, left=a[1] * self.max_step,
                              turn=a[2] * self.max_turn)
        room = self.configs[i].room
        return a[0] * room.width, a[1] * room.depth, a[2] * 360.0

    def _parse_action(self, action):
        """(base N x 3, intent N or None) from an unbatched or batched action, or SocialEnvError."""
        space = self.single_action_space
        if isinstance(space, spaces.Dict):
            if not isinstance(action, dict) or set(action) != {"base", "intent"}:
                raise SocialEnvError(f"action {_brief(action)}: expected a dict with keys 'base' (3 floats) and "
                                     f"'intent' (0-{len(ACTIONS) - 1}), the space {space}")
            base, intent = _numpy(action["base"]), _numpy(action["intent"])
            intent = intent.reshape(-1)
            if intent.shape != (self.num_envs,) or not np.issubdtype(intent.dtype, np.integer) or \
                    (intent < 0).any() or (intent >= len(ACTIONS)).any():
                raise SocialEnvError(f"action intent {_brief(action['intent'])}: expected an integer 0-{len(ACTIONS) - 1} "
                                     f"per env ({', '.join(ACTIONS)})")
            box = space["base"]
        else:
            base, intent, box = _numpy(action), None, space
        if base is None or base.shape not in ((3,), (self.num_envs, 3)) or not np.all(np.isfinite(base)) \
                or (base < box.low - 1e-6).any() or (base > box.high + 1e-6).any():
            what = ("(forward, left, turn) in [-1, 1]" if self.control == "delta"
                    else "(x / width, y / depth, yaw / 360) in [0, 1]")
            raise SocialEnvError(f"action base {_brief(base)}: outside the action space; allowed: 3 floats {what} "
                                 f"per env")
        return base.reshape(self.num_envs, 3).astype(float), intent

    # -- observations, reward, info ----------------------------------------
    def _frame(self) -> dict:
        """RGB and instance maps of the current poses (rendered once per pose)."""
        if self._frame_cache is not None and self._frame_cache[0] == self._version:
            return self._frame_cache[1]
        self.scene.update_render(update_sensors=True, update_human_render_cameras=False)
        self.capture_sensor_data()
        data = self.scene.sensors["camera"].get_obs(rgb=True, depth=False, position=False, segmentation=True)
        ids = data["segmentation"][..., 0].cpu().numpy()
        instances = np.stack([to_instances(lookup, ids[i]) for i, lookup in enumerate(self._lookups)])
        rgb = tone_frames(data["rgb"], self.configs) if self.look() == "textured" else data["rgb"]
        frame = {"rgb": rgb, "segmentation": torch.from_numpy(instances)}
        self._frame_cache = (self._version, frame)
        return frame

    def state_vector(self, i: int = 0) -> np.ndarray:
        features = scene_features(self.configs[i])
        return np.array([*features.values(), *self.poses[i]], np.float32)

    def get_obs(self, info=None, unflattened: bool = False):
        obs = {"state": torch.from_numpy(np.stack([self.state_vector(i) for i in range(self.num_envs)]))}
        visual = self.obs_mode_struct.visual
        if visual.rgb or visual.segmentation:
            frame = self._frame()
            if visual.rgb:
                obs["rgb"] = frame["rgb"].cpu()
            if visual.segmentation:
                obs["segmentation"] = frame["segmentation"]
        return obs

    def _flatten_raw_obs(self, obs):
        return obs

    def evaluate(self) -> dict:
        if not self.configs or len(self.poses) != self.num_envs:
            return dict()
        expected = np.stack([norm_scores(c, s) for c, s in zip(self.configs, self.specs)])
        info = {"expected": torch.from_numpy(expected.astype(np.float32)), "intent": self._intent.clone(),
                "blocked": self._blocked.clone(), "pose": torch.from_numpy(self.poses.astype(np.float32))}
        if self.scorer is not None:
            frame = self._frame()
            rgb, seg = frame["rgb"].cpu().numpy(), frame["segmentation"].numpy()
            predicted = np.stack([self.scorer.scores(rgb[i], seg[i], c) for i, c in enumerate(self.configs)])
            info["predicted"] = torch.from_numpy(predicted.astype(np.float32))
        return info

    def compute_dense_reward(self, obs, action, info):
        scores = info["predicted"] if self.scorer is not None else info["expected"]
        return scores[torch.arange(self.num_envs), info["intent"]]

    def compute_normalized_dense_reward(self, obs, action, info):
        return (self.compute_dense_reward(obs, action, info) - 1) / 4

    def _get_obs_agent(self):
        return dict()

    def get_state_dict(self):
        return self.scene.get_sim_state()


def _moves(item: Item) -> bool:
    """The robot and its work circle are kinematic (they move); everything else is static."""
    return item.agent == 0 or item.name == "work-circle"


def _numpy(value):
    try:
        return np.asarray(value.cpu() if isinstance(value, torch.Tensor) else value, dtype=None)
    except (TypeError, ValueError):
        return None


def _brief(value) -> str:
    text = np.array2string(value, precision=3, separator=", ") if isinstance(value, np.ndarray) else repr(value)
    return " ".join(text.split())[:80]


def make_gym_env(**kwargs) -> gym.Env:
    """``EDDSocialWalk-v1``: one env on the CPU, as a plain gymnasium env (numpy, unbatched)."""
    from mani_skill.utils.registration import make
    from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper

    kwargs.setdefault("sim_backend", "physx_cpu")
    kwargs.setdefault("render_backend", "cpu")
    if kwargs.get("num_envs", 1) != 1 or kwargs["sim_backend"] not in ("physx_cpu", "cpu"):
        raise SocialEnvError(f"{ENV_ID} is one env on the CPU backend; for num_envs > 1 on a GPU use "
                             f"gym.make({BATCHED_ID!r}, num_envs=N, sim_backend='physx_cuda')")
    return CPUGymWrapper(make(BATCHED_ID, **kwargs))


if ENV_ID not in gym.registry:
    gym.register(ENV_ID, entry_point=make_gym_env, max_episode_steps=EPISODE_STEPS)

__all__ = ["BATCHED_ID", "ENV_ID", "ScorerError", "SocialEnvError", "SocialWalkEnv", "SpecError", "make_gym_env",
           "pick_scene"]
