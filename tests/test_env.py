"""EDDSocialWalk-v1: the robot's base moves, the scene's labels follow, bad input is refused.

The footprint and scoring helpers are tested in this process; everything that builds a
ManiSkill env runs in a child process (ManiSkill's SAPIEN render device cannot coexist
with the Renderer other tests made here, see tests/test_maniskill_env.py). Frames are
64x36 to keep the children short.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from edd_sim.labels.norm_model import norm_scores
from edd_sim.sim.appropriateness import ScorerError, action_index
from edd_sim.sim.base_motion import Footprints, ego_target, with_robot_pose
from edd_sim.constants import ACTIONS
from edd_sim.data.scene_jobs import annotate
from edd_sim.scene.sampling import sample_scene
from edd_sim.scene.spec import get_spec

ROOT = Path(__file__).resolve().parents[1]


def _child(script: str, timeout: int = 240) -> str:
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    assert result.returncode == 0 and "DONE" in result.stdout, (result.stdout[-2000:], result.stderr[-4000:])
    return result.stdout


# ---------------------------------------------------------------- in this process
def test_the_robot_stops_before_people_and_walls():
    config = sample_scene(get_spec("Home"), 3)
    fp = Footprints(config)
    robot = config.robot
    assert fp.free(robot.x, robot.y)  # where the sampler put it
    person = config.agents[1]
    move = fp.move((robot.x, robot.y, robot.yaw), (person.x, person.y, 0.0))
    assert move.blocked and fp.free(*move.pose[:2])
    assert np.hypot(move.pose[0] - person.x, move.pose[1] - person.y) > fp.radius
    wall = fp.move((robot.x, robot.y, robot.yaw), (-5.0, robot.y, 180.0))
    assert wall.blocked and wall.pose[0] >= fp.radius
    rng = np.random.default_rng(0)
    assert all(fp.free(*fp.random_pose(rng)[:2]) for _ in range(20))


def test_ego_moves_and_scores_follow_the_pose():
    x, y, yaw = ego_target((1.0, 1.0, 90.0), 0.5, left=0.2, turn=30.0)
    assert np.allclose((x, y, yaw), (0.8, 1.5, 120.0))
    config = sample_scene(get_spec("MeetingRoom"), 1)
    spec = get_spec("MeetingRoom")
    moved = with_robot_pose(config, (1.0, 1.0, 45.0))
    assert moved.agents[1:] == config.agents[1:] and (moved.robot.x, moved.robot.yaw) == (1.0, 45.0)
    expected = annotate(moved, spec, seed=config.seed)["expected"]
    assert np.allclose(norm_scores(moved, spec), [expected[a] for a in ACTIONS], atol=1e-6)


def test_bad_actions_and_runs_are_named():
    assert action_index("Carry Drinks") == 4 and action_index(8) == 8
    for bad in ("Dancing", 9, -1, True):
        with pytest.raises(ScorerError, match="expected one of"):
            action_index(bad)
    from edd_sim.sim.appropriateness import RunScorer

    with pytest.raises(ScorerError, match="no config.yaml"):
        RunScorer(str(ROOT / "no-such-run"))


# ---------------------------------------------------------------- ManiSkill, in a child
ENV_CHECK = """
import numpy as np, gymnasium as gym, warnings
from gymnasium.utils.env_checker import check_env
from edd_sim.sim.social_env import ENV_ID, BATCHED_ID, SocialEnvError, pick_scene
from edd_sim.sim.base_motion import Footprints, ego_target, with_robot_pose
from edd_sim.constants import ACTIONS
from edd_sim.labels.features import scene_features
from edd_sim.data.scene_jobs import annotate
from edd_sim.scene.render import Renderer

warnings.simplefilter("ignore")
env = gym.make(ENV_ID, width=64, height=36)
check_env(env)  # the env as gym.make returns it; dict actions with the intent
obs, info = env.reset(seed=3)
assert env.observation_space.contains(obs)
obs, reward, term, trunc, info = env.step({"base": np.array([0.5, 0.0, 0.0], np.float32), "intent": 7})
assert reward == info["expected"][7] and info["intent"] == 7
for bad in ({"base": np.zeros(3, np.float32), "intent": 9}, np.zeros(3, np.float32)):
    try:
        env.step(bad)
        raise AssertionError(f"accepted {bad}")
    except SocialEnvError as exc:
        assert "\\n" not in str(exc) and "intent" in str(exc), exc
env.close()

# the same scene and labels as generate for the same seed and pose
drinks = ACTIONS.index("Carry Drinks")
env = gym.make(ENV_ID, width=64, height=36, domain="Home", intent="Carry Drinks", max_episode_steps=2)
obs, info = env.reset(seed=3)
config, spec = pick_scene("Home", 3)
base = env.unwrapped
assert base.configs[0] == config and tuple(base.poses[0]) == (config.robot.x, config.robot.y, config.robot.yaw)
action = np.array([1.0, 0.3, 0.5], np.float32)
start = (config.robot.x, config.robot.y, config.robot.yaw)
target = ego_target(start, float(action[0]) * 0.25, left=float(action[1]) * 0.25, turn=float(action[2]) * 30.0)
pose = Footprints(config).move(start, target).pose
obs, reward, term, trunc, info = env.step(action)
assert np.allclose(base.poses[0], pose) and np.allclose(info["pose"], pose, atol=1e-4), (base.poses[0], pose)
moved = with_robot_pose(config, pose)
frame = Renderer(64, 36).render(moved)  # the gym envs draw the textured look by default, the robot moved
assert np.array_equal(obs["segmentation"], frame.instances), "instance maps differ"
assert 1 in np.unique(obs["segmentation"]), "the robot is not in view"
assert np.abs(obs["rgb"].astype(int) - frame.rgb.astype(int)).mean() < 2.0, "RGB differs"
labels = annotate(moved, spec, seed=config.seed)
assert np.allclose(info["expected"], [labels["expected"][a] for a in ACTIONS], atol=1e-5)
assert np.isclose(reward, labels["expected"]["Carry Drinks"], atol=1e-5)
assert np.allclose(obs["state"], [*scene_features(moved).values(), *pose], atol=1e-3)
assert not trunc
obs, reward, term, trunc, info = env.step(np.array([-1.0, 0.0, -1.0], np.float32))
assert trunc, "max_episode_steps=2 ends the episode"
try:
    env.step(np.array([1.5, 0.0, 0.0], np.float32))
    raise AssertionError("accepted an action outside the space")
except SocialEnvError as exc:
    assert "outside the action space" in str(exc) and "[-1, 1]" in str(exc), exc

# seeded resets over domains and shifts; bad ones are named
obs, info = env.reset(seed=5, options={"domain": "Hallway", "shift": "crowd", "severity": 4})
shifted, _ = pick_scene("Hallway", 5, shift="crowd", severity=4)
assert base.configs[0] == shifted and obs["state"][2] == len([a for a in shifted.agents if a.kind in ("adult", "child")])
for options, word in (({"domain": "Nowhere"}, "unknown domain"), ({"shift": "quake"}, "unknown shift"),
                      ({"shift": "crowd", "severity": 9}, "severity")):
    try:
        env.reset(seed=1, options=options)
        raise AssertionError(f"accepted {options}")
    except ValueError as exc:
        assert word in str(exc) and "\\n" not in str(exc), exc
env.close()
for kwargs, word in (({"domain": "Nowhere"}, "known:"), ({"control": "joystick"}, "allowed: delta, pose"),
                     ({"model": "no/such/run"}, "no config.yaml"), ({"num_envs": 2}, "physx_cuda"),
                     ({"width": 8}, "width must be"), ({"obs_mode": "depth"}, "allowed: rgb+segmentation")):
    try:
        gym.make(ENV_ID, **{"width": 64, "height": 36, **kwargs})
        raise AssertionError(f"accepted {kwargs}")
    except ValueError as exc:
        assert word in str(exc) and "\\n" not in str(exc), exc
try:  # ManiSkill itself: several envs in one process need GPU physics
    gym.make(BATCHED_ID, num_envs=2, sim_backend="physx_cpu", render_backend="cpu", width=64, height=36)
    raise AssertionError("two CPU envs in one process")
except RuntimeError as exc:
    assert "multiple environments" in str(exc), exc

# target poses, state only: nothing rendered
env = gym.make(ENV_ID, width=64, height=36, obs_mode="state", control="pose", intent=0)
obs, info = env.reset(seed=2)
assert set(obs) == {"state"} and env.observation_space.contains(obs)
room = env.unwrapped.configs[0].room
obs, reward, term, trunc, info = env.step(np.array([0.5, 0.5, 0.25], np.float32))
fp = Footprints(env.unwrapped.configs[0])
assert info["blocked"] or np.allclose(info["pose"], (room.width / 2, room.depth / 2, 90.0), atol=1e-3)
assert fp.free(*info["pose"][:2]) and reward == info["expected"][0]
print("DONE", flush=True)
"""

MODEL_CHECK = """
import sys, numpy as np, gymnasium as gym, torch, yaml, warnings
from pathlib import Path
from learners.networks import build_model
from learners.protocol import RunConfig
from edd_sim.sim.appropriateness import RunScorer
from edd_sim.sim.social_env import ENV_ID

warnings.simplefilter("ignore")
run = Path(sys.argv[1])
cfg = RunConfig(data="none", folds=1, size=(72, 128))
(run / "folds" / "fold0").mkdir(parents=True)
(run / "config.yaml").write_text(yaml.safe_dump({"config": cfg.to_dict(), "resolved": {"order": ["Home"]}}))
torch.manual_seed(0)  # the head's; the shipped sim encoders: a random MobileNetV2 scores every frame alike
model, _ = build_model(cfg.arch, "sim")
torch.save({"model": model.state_dict(), "history": [], "step": 0}, run / "folds" / "fold0" / "checkpoint.pt")
env = gym.make(ENV_ID, width=64, height=36, intent="Cleaning", model=str(run))
obs, info = env.reset(seed=3)
obs, reward, term, trunc, info = env.step(np.array([0.5, 0.0, 0.0], np.float32))
again = RunScorer(str(run)).scores(obs["rgb"], obs["segmentation"], env.unwrapped.configs[0])
assert np.allclose(info["predicted"], again, atol=1e-4), (info["predicted"], again)
other = RunScorer(str(run)).scores(np.ascontiguousarray(obs["rgb"][::-1]), np.ascontiguousarray(obs["segmentation"][::-1]),
                                   env.unwrapped.configs[0])
assert np.abs(other - again).max() > 1e-3, "the scores do not depend on the frame"
assert np.isclose(reward, info["predicted"][7]) and not np.allclose(info["predicted"], info["expected"])
try:
    gym.make(ENV_ID, width=64, height=36, model=str(run), fold=3)
    raise AssertionError("accepted fold 3 of a one-fold run")
except ValueError as exc:
    assert "fold 3" in str(exc) and "allowed: 0-0" in str(exc), exc
print("DONE", flush=True)
"""

WALK = """
import json, sys
sys.path.insert(0, "scripts")
from pathlib import Path
from walk_robot import walk
summary = walk("Home", 3, "Carry Drinks", 4, Path(sys.argv[1]), (64, 36), candidates=6, log=lambda *a: None)
print(json.dumps(summary))
print("DONE", flush=True)
"""


@pytest.mark.slow
def test_env_passes_check_env_and_matches_generate():
    _child(ENV_CHECK)


@pytest.mark.slow
def test_a_trained_run_gives_the_reward(tmp_path):
    result = subprocess.run([sys.executable, "-c", MODEL_CHECK, str(tmp_path / "run")], capture_output=True,
                            text=True, timeout=240, cwd=ROOT)
    assert result.returncode == 0 and "DONE" in result.stdout, result.stderr[-4000:]


def test_walk_example_climbs_and_writes_rerun_and_png(tmp_path):
    result = subprocess.run([sys.executable, "-c", WALK, str(tmp_path)], capture_output=True, text=True,
                            timeout=240, cwd=ROOT)
    assert result.returncode == 0 and "DONE" in result.stdout, result.stderr[-4000:]
    summary = json.loads(result.stdout.splitlines()[-2])
    assert summary["steps"] == 4 and summary["best_reward"] >= summary["start_reward"]
    assert summary["final_reward"] >= summary["start_reward"]  # it only ever takes the best candidate or stays
    assert (tmp_path / "walk.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    from rerun.chunk import RrdReader

    chunks = list(RrdReader(tmp_path / "walk.rrd").stream())
    rows = {}
    for chunk in chunks:
        rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
    assert rows.get("/reward") == 4 and rows.get("/map/trajectory") == 4, rows
    assert sum(1 for path in rows if path.startswith("/expected/")) == len(ACTIONS)
