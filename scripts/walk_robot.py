"""Walk the robot from a random pose towards where one action is most appropriate.

    .venv/bin/python scripts/walk_robot.py --domain Home --seed 3 --action "Carry Drinks" --steps 200 \\
        --out out/walk [--picture docs/walk.png] [--shift crowd --severity 3] [--model RUN]

A random-search policy in ``EDDSocialWalk-v1``: each step it tries ``--candidates``
random base moves on the scene's footprints, scores where each would leave the robot
with the norm model (no rendering), and takes the best one in the env; the env's reward
is the intended action's expected score there (or ``--model RUN``'s prediction on the
rendered frame). Writes ``OUT/walk.rrd`` (Rerun: the reward and all nine expected
scores over the steps, the top-down trajectory, the camera frames) and ``OUT/walk.png``
(the room from above with the path, beside the first and the last camera frame), and
prints the start and the best pose and their rewards.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from edd_sim.labels.norm_model import norm_scores
from edd_sim.sim.appropriateness import action_index
from edd_sim.sim.base_motion import Footprints, ego_target, with_robot_pose
from edd_sim.constants import ACTIONS
from edd_sim.io import write_png
from edd_sim.scene.render import parse_size
from edd_sim.sim.social_env import ENV_ID, pick_scene

MAP_PX_PER_M = 40


def choose_move(footprints: Footprints, config, spec, pose, intent: int, rng: np.random.Generator,
                candidates: int, max_step: float, max_turn: float) -> tuple[np.ndarray, float]:
    """The best of ``candidates`` random ego moves (and standing still) by the norm model's score there."""
    moves = np.vstack([np.zeros(3), rng.uniform(-1, 1, (candidates, 3))]).astype(np.float32)
    best, best_score = moves[0], -np.inf
    for a in moves:
        target = ego_target(pose, a[0] * max_step, left=a[1] * max_step, turn=a[2] * max_turn)
        end = footprints.move(pose, target).pose
        score = norm_scores(with_robot_pose(config, end), spec)[intent]
        if score > best_score:
            best, best_score = a, score
    return best, float(best_score)


def top_down(config, footprints: Footprints, path: np.ndarray) -> np.ndarray:
    """The room from above: obstacles grey, people by kind, the path from blue (start) to red (end)."""
    import cv2

    from shapely.geometry import Point

    w, d = config.room.width, config.room.depth
    image = np.full((int(d * MAP_PX_PER_M) + 1, int(w * MAP_PX_PER_M) + 1, 3), 245, np.uint8)

    def px(x, y):
        return int(round(x * MAP_PX_PER_M)), int(round((d - y) * MAP_PX_PER_M))

    ys, xs = np.mgrid[0:image.shape[0]:4, 0:image.shape[1]:4]
    for u, v in zip(xs.ravel(), ys.ravel()):
        x, y = u / MAP_PX_PER_M, d - v / MAP_PX_PER_M
        if footprints.obstacles is not None and footprints.obstacles.contains(Point(x, y)):
            image[v:v + 4, u:u + 4] = (170, 170, 170)
    colours = {"adult": (40, 120, 40), "child": (200, 140, 0), "dog": (120, 60, 20), "cat": (150, 80, 150)}
    for a in config.agents[1:]:
        cv2.circle(image, px(a.x, a.y), 7, colours.get(a.kind, (0, 0, 0)), -1)
    for k in range(1, len(path)):
        t = k / max(1, len(path) - 1)
        cv2.line(image, px(*path[k - 1, :2]), px(*path[k, :2]), (int(255 * t), 40, int(255 * (1 - t))), 2)
    for pose, colour in ((path[0], (0, 0, 255)), (path[-1], (255, 0, 0))):
        x, y, yaw = pose
        cv2.circle(image, px(x, y), int(footprints.radius * MAP_PX_PER_M), colour, 2)
        tip = (x + 0.5 * np.cos(np.radians(yaw)), y + 0.5 * np.sin(np.radians(yaw)))
        cv2.line(image, px(x, y), px(*tip), colour, 2)
    return image


def picture(map_image: np.ndarray, first: np.ndarray, last: np.ndarray) -> np.ndarray:
    """The map beside the first and last camera frames, all at the map's height."""
    import cv2

    h = map_image.shape[0]
    frames = [cv2.resize(f, (int(f.shape[1] * h / f.shape[0]), h), interpolation=cv2.INTER_NEAREST) for f in (first, last)]
    gap = np.full((h, 6, 3), 255, np.uint8)
    return np.hstack([map_image, gap, frames[0], gap, frames[1]])


def walk(domain: str, seed: int, action: str, steps: int, out: Path, size=(144, 256), candidates: int = 16,
         shift: str | None = None, severity: int = 3, model: str | None = None, picture_path: Path | None = None,
         log=print) -> dict:
    import gymnasium as gym
    import rerun as rr

    intent = action_index(action)
    height, width = size
    config, spec = pick_scene(domain, seed, shift=shift, severity=severity)
    footprints = Footprints(config)
    rng = np.random.default_rng([seed, intent])
    start = footprints.random_pose(rng)
    env = gym.make(ENV_ID, domain=domain, shift=shift, severity=severity, width=width, height=height, intent=intent,
                   model=model, max_episode_steps=steps)
    base = env.unwrapped
    out.mkdir(parents=True, exist_ok=True)
    rr.init("edd_sim_walk", spawn=False)
    rr.save(str(out / "walk.rrd"))
    rr.log("map/obstacles", rr.LineStrips2D([[(0, 0), (config.room.width, 0), (config.room.width, config.room.depth),
                                              (0, config.room.depth), (0, 0)]]), static=True)
    rr.log("map/people", rr.Points2D([(a.x, a.y) for a in config.agents[1:]], radii=0.25), static=True)
    obs, info = env.reset(seed=seed, options={"robot_pose": start})
    path, rewards = [np.asarray(info["pose"], float)], [float(info["expected"][intent])]
    first = obs["rgb"]
    for t in range(steps):
        pose = tuple(base.poses[0])
        move, _ = choose_move(footprints, base.configs[0], spec, pose, intent, rng, candidates, base.max_step, base.max_turn)
        obs, reward, terminated, truncated, info = env.step(move)
        path.append(np.asarray(info["pose"], float))
        rewards.append(float(reward))
        rr.set_time("step", sequence=t + 1)
        rr.log("reward", rr.Scalars(float(reward)))
        for name, score in zip(ACTIONS, np.asarray(info["expected"], float)):
            rr.log(f"expected/{name.replace(' ', '_')}", rr.Scalars(score))
        rr.log("map/trajectory", rr.LineStrips2D([np.array(path)[:, :2]]))
        rr.log("map/robot", rr.Points2D([path[-1][:2]], radii=footprints.radius))
        rr.log("camera/rgb", rr.Image(obs["rgb"]))
        if terminated or truncated:
            break
    env.close()
    path_arr = np.array(path)
    image = picture(top_down(config, footprints, path_arr), first, obs["rgb"])
    written = [write_png(out / "walk.png", image)]
    if picture_path is not None:
        written.append(write_png(picture_path, image))
    best = int(np.argmax(rewards))
    summary = {"action": ACTIONS[intent], "start": path[0].tolist(), "start_reward": rewards[0],
               "best": path[best].tolist(), "best_reward": rewards[best], "final_reward": rewards[-1],
               "steps": len(rewards) - 1}
    log(f"{ACTIONS[intent]}: {rewards[0]:.3f} at the start {_pose(path[0])}, best {rewards[best]:.3f} "
        f"at {_pose(path[best])} (step {best}), {rewards[-1]:.3f} at the end")
    log(f"wrote {out / 'walk.rrd'} and {', '.join(map(str, written))}")
    return summary


def _pose(pose) -> str:
    x, y, yaw = pose
    return f"(x {x:.2f} m, y {y:.2f} m, yaw {yaw:.0f} deg)"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--domain", default="Home")
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--action", default="Carry Drinks", help=f"one of: {', '.join(ACTIONS)}")
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--candidates", type=int, default=16)
    parser.add_argument("--size", default="256x144")
    parser.add_argument("--shift")
    parser.add_argument("--severity", type=int, default=3)
    parser.add_argument("--model", help="a trained EDD run: its prediction on the frame is the reward")
    parser.add_argument("--out", default="out/walk")
    parser.add_argument("--picture", help="also write the picture here (e.g. docs/walk.png)")
    args = parser.parse_args(argv)
    try:
        if args.steps < 1:
            raise ValueError(f"--steps {args.steps}: must be at least 1")
        walk(args.domain, args.seed, args.action, args.steps, Path(args.out), parse_size(args.size), args.candidates,
             args.shift, args.severity, args.model, Path(args.picture) if args.picture else None)
    except ValueError as exc:
        raise SystemExit(f"walk_robot: {exc}") from None


if __name__ == "__main__":
    main()
