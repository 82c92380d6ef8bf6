"""Moving the robot's base through a scene: shapely footprints, as the sampler places things.

The robot is a disc of its embodiment's radius (:data:`edd_sim.scene.sampling.ROBOT_RADII`).
It may stand wherever that disc lies inside the room (the sampler's margin) and
touches no solid furniture footprint, no other agent's disc and not the floor under
the camera; rugs, doors and
windows do not block it. A move is checked along its path: the robot goes as far as
it can towards the target and stops before the first contact (``blocked`` is then
True). Poses are ``(x, y, yaw)`` in metres and degrees, as in :class:`SceneConfig`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from shapely.geometry import Point
from shapely.ops import unary_union
from shapely.prepared import prep

from edd_sim.scene.assets import furniture_recipes
from edd_sim.scene.sampling import AGENT_RADIUS, ROBOT_RADII, ROBOT_RADIUS, Layout, footprint
from edd_sim.scene.scene_config import SceneConfig

PATH_STEP = 0.05  # metres between the collision checks along one move
CAMERA_CLEARANCE = 0.7  # metres around the camera's foot that the sampler keeps free


@dataclass(frozen=True)
class Move:
    pose: tuple[float, float, float]  # where the robot ended up
    blocked: bool  # it stopped short of the target (a wall, furniture or an agent)


class Footprints:
    """The floor of one scene as the robot's base sees it."""

    def __init__(self, config: SceneConfig):
        self.config = config
        self.radius = ROBOT_RADII.get(config.robot.model, ROBOT_RADIUS)
        recipes = furniture_recipes()
        shapes = [footprint(f.x, f.y, yaw=f.yaw, depth=f.size[1], length=f.size[0]) for f in config.furniture
                  if recipes[f.kind].solid and not recipes[f.kind].wall]
        shapes += [Point(a.x, a.y).buffer(AGENT_RADIUS.get(a.kind, ROBOT_RADIUS), quad_segs=6) for a in config.agents[1:]]
        shapes.append(Point(*config.camera.position[:2]).buffer(CAMERA_CLEARANCE))  # as the sampler keeps the lens clear
        self.obstacles = prep(unary_union(shapes)) if shapes else None
        self.inside = prep(Layout(config.room).inside)

    def free(self, x: float, y: float) -> bool:
        """Whether the robot's disc fits at (x, y)."""
        disc = Point(x, y).buffer(self.radius, quad_segs=6)
        return self.inside.contains(disc) and (self.obstacles is None or not self.obstacles.intersects(disc))

    def move(self, pose: tuple[float, float, float], target: tuple[float, float, float]) -> Move:
        """From ``pose`` straight towards ``target``: the last free point on the way (yaw turns freely)."""
        x0, y0, _ = pose
        x1, y1, yaw = target
        steps = max(1, math.ceil(math.hypot(x1 - x0, y1 - y0) / PATH_STEP))
        x, y = x0, y0
        for k in range(1, steps + 1):
            t = k / steps
            xt, yt = x0 + t * (x1 - x0), y0 + t * (y1 - y0)
            if not self.free(xt, yt):
                return Move((round(x, 4), round(y, 4), round(yaw % 360, 3)), True)
            x, y = xt, yt
        return Move((round(x, 4), round(y, 4), round(yaw % 360, 3)), False)

    def random_pose(self, rng: np.random.Generator, attempts: int = 500) -> tuple[float, float, float]:
        """A free pose drawn uniformly over the room (the scene's own pose if none is found)."""
        room = self.config.room
        for _ in range(attempts):
            x, y = rng.uniform(0, room.width), rng.uniform(0, room.depth)
            if self.free(x, y):
                return round(float(x), 4), round(float(y), 4), round(float(rng.uniform(0, 360)), 3)
        robot = self.config.robot
        return robot.x, robot.y, robot.yaw


def ego_target(pose: tuple[float, float, float], forward: float, *, left: float,
               turn: float) -> tuple[float, float, float]:
    """The pose ``forward`` metres ahead and ``left`` metres to the left of ``pose``, turned by ``turn`` degrees."""
    x, y, yaw = pose
    c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    return x + c * forward - s * left, y + s * forward + c * left, (yaw + turn) % 360


def with_robot_pose(config: SceneConfig, pose: tuple[float, float, float]) -> SceneConfig:
    """``config`` with the robot (agents[0]) at ``pose``; nothing else changes."""
    x, y, yaw = pose
    robot = dataclasses.replace(config.robot, x=float(x), y=float(y), yaw=float(yaw) % 360)
    return config.replace(agents=(robot, *config.agents[1:]))
