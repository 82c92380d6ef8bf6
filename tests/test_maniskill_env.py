"""The ManiSkill env builds the same scene as the stand-alone renderer.

Run in a child process: ManiSkill sets up its own SAPIEN render device, which cannot
coexist with the one the other tests' Renderer already made in the pytest process.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

CHECK = """
import numpy as np, gymnasium as gym
import edd_sim.sim.maniskill_env  # registers EDDSocialScene-v1
from edd_sim.scene.render import Renderer

env = gym.make("EDDSocialScene-v1", obs_mode="rgb+segmentation", sim_backend="physx_cpu", render_backend="cpu",
               domain="Home", seed=3)
obs, _ = env.reset()
camera = obs["sensor_data"]["camera"]
rgb = camera["rgb"][0].numpy()
instances = env.unwrapped.instance_map(camera["segmentation"][0, ..., 0].numpy())
frame = Renderer(256, 144, style="flat").render(env.unwrapped.config)  # the env draws the flat look
assert np.array_equal(instances, frame.instances), "instance maps differ"
assert np.abs(rgb.astype(int) - frame.rgb.astype(int)).mean() < 2.0, "RGB differs"
obs, _ = env.reset(options={"domain": "Hallway", "seed": 1, "reconfigure": True})
assert env.unwrapped.config.domain == "Hallway"
ids = set(np.unique(env.unwrapped.instance_map(obs["sensor_data"]["camera"]["segmentation"][0, ..., 0].numpy())))
assert 1 in ids and ids <= set(range(len(env.unwrapped.config.agents) + 1)), ids
print("MATCH", flush=True)
"""


@pytest.mark.slow
def test_env_observation_matches_the_renderer():
    result = subprocess.run([sys.executable, "-c", CHECK], capture_output=True, text=True, timeout=300)
    assert "MATCH" in result.stdout, result.stderr[-3000:]
