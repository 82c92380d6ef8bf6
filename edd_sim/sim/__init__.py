"""The simulation loop: ManiSkill envs, base motion, appropriateness scoring."""
