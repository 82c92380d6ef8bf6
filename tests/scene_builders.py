"""Hand-built SceneConfigs for tests: a bare room with the robot and whoever you place.

Positions are floor (x, y) in metres; yaw in degrees counter-clockwise from +x.
"""

from __future__ import annotations

import math

from edd_sim.scene.scene_config import Agent, Camera, Furniture, Group, Lighting, Room, SceneConfig

HEIGHTS = {"adult": 1.75, "child": 1.1, "dog": 0.5, "cat": 0.3, "robot": 1.2}


def agent(kind: str, x: float, y: float, yaw: float = 0.0, posture: str = "standing", group: int = -1) -> Agent:
    return Agent(kind=kind, x=x, y=y, yaw=yaw, height=HEIGHTS[kind], posture=posture, group=group,
                 model="pepper" if kind == "robot" else "")


def facing_point(x: float, y: float, tx: float, ty: float) -> float:
    """Yaw (degrees) of an agent at (x, y) looking at (tx, ty)."""
    return math.degrees(math.atan2(ty - y, tx - x))


def scene(robot: Agent | None = None, others: tuple[Agent, ...] = (), groups: tuple[Group, ...] = (),
          furniture: tuple[Furniture, ...] = (), music: bool = False, work_radius: float = 1.0,
          width: float = 10.0, depth: float = 8.0, domain: str = "Home") -> SceneConfig:
    """A scene with the robot (default: at (5, 4) facing +x) and the given agents."""
    robot = robot or agent("robot", 5.0, 4.0, 0.0)
    return SceneConfig(
        domain=domain, seed=0,
        room=Room(width=width, depth=depth, height=2.8, wall_color=(0.9, 0.9, 0.9), floor_color=(0.5, 0.4, 0.3)),
        furniture=furniture, agents=(robot, *others), groups=groups, music=music, work_radius=work_radius,
        lighting=Lighting(ambient=(0.3, 0.3, 0.3)),
        camera=Camera(position=(0.5, 0.5, 2.5), look_at=(5.0, 4.0, 0.0), fovy=60.0),
    )


def ring(cx: float, cy: float, radius: float, n: int, group: int = 0, start: float = 90.0) -> tuple[Agent, ...]:
    """``n`` adults evenly on a circle around (cx, cy), all facing the centre."""
    members = []
    for i in range(n):
        a = math.radians(start + 360.0 * i / n)
        x, y = cx + radius * math.cos(a), cy + radius * math.sin(a)
        members.append(agent("adult", x, y, facing_point(x, y, cx, cy), group=group))
    return tuple(members)


def table(kind: str, x: float, y: float) -> Furniture:
    return Furniture(kind=kind, x=x, y=y, yaw=0.0, size=(2.0, 1.0, 0.75), color=(0.5, 0.3, 0.2))
