"""Steps per second of EDDSocialWalk-v1, two settings in the same run (alternating rounds).

    nice -n 10 .venv/bin/python benchmarks/bench_env.py [--steps 50] [--rounds 5] [--size 256x144]
    nice -n 10 .venv/bin/python benchmarks/bench_env.py --vector 2      # also 2 envs in 2 processes
    .venv/bin/python benchmarks/bench_env.py --gpu --num-envs 16   # where a GPU is lent

On the CPU ManiSkill allows one env per process, so the sides are one env with
rendering (``obs_mode="rgb+segmentation"``: a frame per step), one without
(``obs_mode="state"``: footprints, features and the norm model only) and ``--vector N``
rendering envs in N processes (gymnasium's ``AsyncVectorEnv``, ``0`` leaves it out).
With ``--gpu`` the sides are 1 and N parallel envs of ``EDDSocialWalkBatched-v1`` on
``physx_cuda``. Steps/s counts env-steps (N per call of a vector of N). The headlines
are ``benchmarks/measure.py``'s medians of per-round speed ratios.
"""

from __future__ import annotations

import argparse
import sys
from functools import partial
from pathlib import Path

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from measure import alternate, record  # noqa: E402

from edd_sim.scene.render import parse_size  # noqa: E402
from edd_sim.sim.social_env import BATCHED_ID, ENV_ID  # noqa: E402


def runner(env, steps: int, seed: int, n: int | None = None):
    """A callable that takes ``steps`` random in-space actions, resetting when an episode ends.

    ``n`` is None for the plain env (unbatched numpy) and the number of parallel envs otherwise."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    shape = (3,) if n is None else (n, 3)

    def ended(flags) -> bool:
        return bool(np.any(flags.cpu().numpy() if hasattr(flags, "cpu") else flags))

    def run() -> None:
        for _ in range(steps):
            _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, shape).astype(np.float32))
            if ended(terminated) or ended(truncated):
                env.reset()

    return run


def make_env(**kwargs):
    """``gym.make`` of the walking env (module level: AsyncVectorEnv's spawned workers unpickle it)."""
    import edd_sim.sim.social_env  # noqa: F401 - registers the env id in the worker

    return gym.make(ENV_ID, **kwargs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=50, help="steps per env per side per round")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--size", default="256x144")
    parser.add_argument("--domain", default="Home")
    parser.add_argument("--gpu", action="store_true", help="1 vs N parallel envs on physx_cuda")
    parser.add_argument("--num-envs", type=int, default=16, help="with --gpu")
    parser.add_argument("--vector", type=int, default=2, help="CPU: N envs in N processes (0: leave out)")
    args = parser.parse_args()
    height, width = parse_size(args.size)
    common = dict(domain=args.domain, width=width, height=height, intent="Carry Drinks")
    if args.gpu:
        sides = {"1 env": 1, f"{args.num_envs} envs": args.num_envs}
        envs = {name: gym.make(BATCHED_ID, num_envs=n, sim_backend="physx_cuda", render_backend="gpu",
                               obs_mode="rgb+segmentation", **common) for name, n in sides.items()}
        work = {name: args.steps * n for name, n in sides.items()}
        fns = {name: runner(envs[name], args.steps, 0, n) for name, n in sides.items()}
    else:
        sides = {"1 env, state": 1, "1 env, rgb+segmentation": 1}
        envs = {name: make_env(obs_mode=name.split(", ")[1], max_episode_steps=10 ** 6, **common) for name in sides}
        fns = {name: runner(env, args.steps, 0) for name, env in envs.items()}
        if args.vector > 0:
            name = f"{args.vector} envs, rgb+segmentation"
            sides[name] = args.vector
            envs[name] = gym.vector.AsyncVectorEnv(
                [partial(make_env, max_episode_steps=10 ** 6, **common)] * args.vector, context="spawn")
            fns[name] = runner(envs[name], args.steps, 0, args.vector)
        work = {name: args.steps * n for name, n in sides.items()}
    timings = alternate(fns, rounds=args.rounds)
    names = list(sides)
    print(f"EDDSocialWalk ({args.domain}, {width}x{height}, {args.steps} steps per env per side per round)")
    print(timings.summary())
    for name, secs in timings.seconds.items():
        print(f"{name:>32}: {work[name] / np.median(secs):.1f} env-steps/s")
    print(timings.ratio(names[1], names[0]))
    if len(names) > 2:  # N envs do N times the work of one per round: the env-steps/s ratio
        r = [work[names[2]] / c / (work[names[1]] / b) for b, c in zip(timings.seconds[names[1]], timings.seconds[names[2]])]
        print(f"{names[2]} / {names[1]} env-steps/s: median {np.median(r):.3f} (min {min(r):.3f}, max {max(r):.3f}) "
              f"over {len(r)} rounds")
    for env in envs.values():
        env.close()
    rates = ", ".join(f"{name} {work[name] / np.median(secs):.0f}" for name, secs in timings.seconds.items())
    record("bench_env.py", "`EDDSocialWalk-v1` env-steps per second: without vs with rendering"
               + (", 1 env vs N in N processes" if len(names) > 2 else ""),
               f"{rates} env-steps/s; {names[1]} / {names[0]} speed {timings.headline(names[1], names[0])}; "
               f"{timings.load_text()}")


if __name__ == "__main__":
    main()
