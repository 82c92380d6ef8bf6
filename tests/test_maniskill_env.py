"""The ManiSkill env builds the same scene as the stand-alone renderer."""

from __future__ import annotations

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")


@pytest.mark.slow
def test_env_observation_matches_the_renderer():
    import edd_sim.maniskill_env  # noqa: F401 - registers EDDSocialScene-v1
    from edd_sim.render import Renderer

    env = gym.make("EDDSocialScene-v1", obs_mode="rgb+segmentation", sim_backend="physx_cpu", render_backend="cpu",
                   domain="Home", seed=3)
    try:
        obs, _ = env.reset()
        camera = obs["sensor_data"]["camera"]
        rgb = camera["rgb"][0].numpy()
        instances = env.unwrapped.instance_map(camera["segmentation"][0, ..., 0].numpy())
        frame = Renderer(256, 144).render(env.unwrapped.config)
        assert np.array_equal(instances, frame.instances)
        assert np.abs(rgb.astype(int) - frame.rgb.astype(int)).mean() < 2.0
        # A new scene from a domain spec in the same env.
        obs, _ = env.reset(options={"domain": "Hallway", "seed": 1, "reconfigure": True})
        assert env.unwrapped.config.domain == "Hallway"
        ids = set(np.unique(env.unwrapped.instance_map(obs["sensor_data"]["camera"]["segmentation"][0, ..., 0].numpy())))
        assert 1 in ids and ids <= set(range(len(env.unwrapped.config.agents) + 1))
    finally:
        env.close()
