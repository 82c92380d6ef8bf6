"""The ManiSkill env builds the same scene as the stand-alone renderer.

Run in a child process: ManiSkill sets up its own SAPIEN render device, which cannot
coexist with the one the other tests' Renderer already made in the pytest process.
"""

from __future__ import annotations

import subprocess
import sys

CHECK = """
import numpy as np, gymnasium as gym
import edd_sim.sim.maniskill_env  # registers EDDSocialScene-v1
from edd_sim.scene.render import Renderer

looks = {}
for style in ("textured", "flat"):  # the env draws the look generate --style draws
    env = gym.make("EDDSocialScene-v1", obs_mode="rgb+segmentation", sim_backend="physx_cpu", render_backend="cpu",
                   domain="Home", seed=3, style=style)
    obs, _ = env.reset()
    camera = obs["sensor_data"]["camera"]
    rgb = camera["rgb"][0].numpy()
    instances = env.unwrapped.instance_map(camera["segmentation"][0, ..., 0].numpy())
    frame = Renderer(256, 144, style=style).render(env.unwrapped.config)
    assert np.array_equal(instances, frame.instances), f"{style}: instance maps differ"
    assert np.abs(rgb.astype(int) - frame.rgb.astype(int)).mean() < 2.0, f"{style}: RGB differs"
    looks[style] = rgb.astype(int)
assert np.abs(looks["textured"] - looks["flat"]).mean() > 5, "the two styles look the same"
obs, _ = env.reset(options={"domain": "Hallway", "seed": 1, "reconfigure": True})
assert env.unwrapped.config.domain == "Hallway"
ids = set(np.unique(env.unwrapped.instance_map(obs["sensor_data"]["camera"]["segmentation"][0, ..., 0].numpy())))
assert 1 in ids and ids <= set(range(len(env.unwrapped.config.agents) + 1)), ids
print("MATCH", flush=True)
"""


def test_env_observation_matches_the_renderer():
    result = subprocess.run([sys.executable, "-c", CHECK], capture_output=True, text=True, timeout=300)
    assert "MATCH" in result.stdout, result.stderr[-3000:]
