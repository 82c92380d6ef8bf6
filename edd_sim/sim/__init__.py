"""The simulation loop: ManiSkill envs, base motion, appropriateness scoring."""

from __future__ import annotations


def register_envs() -> tuple[str, str]:
    """Register edd-sim's gymnasium envs, so that ``gym.make`` finds them.

    Importing :mod:`edd_sim.sim.social_env` registers them too; this function does it without
    an import kept for its side effect. Calling it again does nothing more.

    Returns:
        The two env ids: ``EDDSocialWalk-v1`` (one numpy env on the CPU, for ``gym.make``) and
        ``EDDSocialWalkBatched-v1`` (ManiSkill's batched torch env, for ``num_envs > 1`` on a GPU).
    """
    from .social_env import BATCHED_ID, ENV_ID

    return ENV_ID, BATCHED_ID
