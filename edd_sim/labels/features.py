"""MannersDB scene features computed from a SceneConfig.

:func:`scene_features` returns the 29 raw MannersDB feature columns
(:data:`edd_sim.constants.MANNERSDB_FEATURES`) in raw units, as
``shared/norms/mannersdb-features.md`` defines them (the *intended* definitions,
not the original generator's bookkeeping bugs):

* Distances are metres, directions degrees in [0, 360). An absent agent has
  distance **50** and direction **1000**; real distances are capped just below 50
  so they never read as "absent".
* ``rel(a, b) = mod(yaw_a - atan2(dy, dx), 360)`` in our right-handed, z-up frame
  with yaw counter-clockwise from +x: 0 is straight ahead, 90 is on a's **right**.
* ``facing(theta) = theta < 45 or theta > 320`` (asymmetric window; 1000 gives 0).

Who counts as what (agents[0] is the robot; other robots are ignored):

* H (humans) = adults and children in any posture. "Sofa occupants" are the
  people whose posture is sitting or lying (on any seat): they are counted in
  ``Number of people sitting/laying in sofa?`` and skipped in H'. A seated child
  is still a child (it counts in the child features too).
* H' = H without the sofa occupants; it ranks the humans for
  ``Direction from closest human to robot`` and the ``... human facing robot?``
  flags.
* Distances are floor (x-y) distances between agent origins. MannersDB used 3-D
  distances, which differ for sofa occupants by their height above the floor
  (0.2-0.6 m); that detail is ignored here.
* Animals are dogs and cats. MannersDB had at most one; with several pets the
  distance is to the closest one and ``Number of animals`` is their count (the
  norm model caps the count at its fitted maximum of 1, see
  :mod:`edd_sim.labels.norm_model`).
* Groups come from ``config.groups`` and the members' ``agent.group`` index
  (groups without human members are ignored). With several groups, the features
  describe the one the robot is in (``robot.group`` or within its radius of the
  centre; the nearest centre if it is within several), otherwise the group whose
  centre is closest to the robot. ``Group radius`` is the group's declared
  radius; ``Distance to group`` is robot-to-centre, 0 when the robot is within.
* ``Robot work radius`` is ``config.work_radius``; rendered scenes are "circle"
  scenes (``Using circle`` = 1, ``Using arrow`` = 0). The norm model handles the
  arrow model used for Starting a conversation.

:func:`scene_terms` gives the extra scene terms a domain's norms may read
(:data:`edd_sim.scene.spec.SCENE_TERMS`).
"""

from __future__ import annotations

import math

from edd_sim.constants import MANNERSDB_FEATURES
from edd_sim.scene.scene_config import Agent, SceneConfig

ABSENT_DISTANCE = 50.0
ABSENT_DIRECTION = 1000.0
HUMAN_KINDS = ("adult", "child")
ANIMAL_KINDS = ("dog", "cat")
SOFA_POSTURES = ("sitting", "lying")
NEAR_ROBOT_M = 1.5  # "people near robot": humans within this floor distance
_MAX_DISTANCE = 49.99  # real distances stay below the absent sentinel


def rel(a: Agent, bx: float, by: float) -> float:
    """Direction of point (bx, by) seen from agent ``a``: degrees clockwise from a's heading."""
    theta = (a.yaw - math.degrees(math.atan2(by - a.y, bx - a.x))) % 360.0
    return 0.0 if theta >= 360.0 else theta  # float modulo can round up to 360


def facing(theta: float) -> float:
    """MannersDB's facing window: 1.0 if ``theta`` lies in (-40, +45) degrees, else 0.0."""
    return float(theta < 45.0 or 320.0 < theta < ABSENT_DIRECTION)


def _distance(a: Agent, bx: float, by: float) -> float:
    return min(math.hypot(bx - a.x, by - a.y), _MAX_DISTANCE)


def _is_sofa(agent: Agent) -> bool:
    return agent.posture in SOFA_POSTURES


def _group_features(config: SceneConfig) -> dict[str, float]:
    robot = config.robot
    candidates = []  # (robot is outside, distance to centre, group index, member count)
    for i, group in enumerate(config.groups):
        members = sum(1 for a in config.agents[1:] if a.group == i and a.kind in HUMAN_KINDS)
        if members == 0:
            continue
        d = _distance(robot, group.cx, group.cy)
        within = robot.group == i or d < group.radius
        candidates.append((not within, d, i, members))
    if not candidates:
        return {"Number of people in group": 0.0, "Group radius": ABSENT_DISTANCE,
                "Distance to group": ABSENT_DISTANCE, "Robot within group?": 0.0, "Robot facing group?": 0.0}
    outside, d, i, members = min(candidates)
    group = config.groups[i]
    return {
        "Number of people in group": float(members),
        "Group radius": float(group.radius),
        "Distance to group": d if outside else 0.0,
        "Robot within group?": float(not outside),
        "Robot facing group?": facing(rel(robot, group.cx, group.cy)) if outside else 1.0,
    }


def scene_features(config: SceneConfig) -> dict[str, float]:
    """The 29 MannersDB raw features of a scene, keyed by their CSV column names, in CSV order."""
    robot = config.robot
    others = config.agents[1:]
    humans = [a for a in others if a.kind in HUMAN_KINDS]
    standing = [a for a in humans if not _is_sofa(a)]  # H'
    children = [a for a in humans if a.kind == "child"]
    animals = [a for a in others if a.kind in ANIMAL_KINDS]

    def by_distance(agents: list[Agent]) -> list[tuple[float, Agent]]:
        return sorted(((_distance(robot, a.x, a.y), a) for a in agents), key=lambda t: t[0])  # stable: ties by index

    def closest(agents: list[Agent]) -> float:
        return by_distance(agents)[0][0] if agents else ABSENT_DISTANCE

    f: dict[str, float] = {"Using circle": 1.0, "Using arrow": 0.0, "Number of people": float(len(humans))}
    f.update(_group_features(config))
    f["Robot work radius"] = float(config.work_radius)

    ranked = by_distance(humans)
    ordinals = ("closest", "2nd closest", "3rd closest")
    for k, name in enumerate(ordinals):
        if k < len(ranked):
            d, h = ranked[k]
            f[f"Distance to {name} human"] = d
            f[f"Direction to {name} human"] = rel(robot, h.x, h.y)
        else:
            f[f"Distance to {name} human"] = ABSENT_DISTANCE
            f[f"Direction to {name} human"] = ABSENT_DIRECTION

    ranked_standing = by_distance(standing)
    towards_robot = [rel(h, robot.x, robot.y) for _, h in ranked_standing[:3]]
    towards_robot += [ABSENT_DIRECTION] * (3 - len(towards_robot))
    f["Direction from closest human to robot"] = towards_robot[0]
    for name in ordinals:
        f[f"Robot facing {name} human?"] = facing(f[f"Direction to {name} human"])
    f["Closest human facing robot?"] = facing(towards_robot[0])
    f["2nd closest human facing robot?"] = facing(towards_robot[1])
    f["3d closest human facing robot?"] = facing(towards_robot[2])

    f["Number of children"] = float(len(children))
    f["Distance to closest child"] = closest(children)
    f["Number of animals"] = float(len(animals))
    f["Distance to closest animal"] = closest(animals)
    f["Number of people sitting/laying in sofa?"] = float(sum(_is_sofa(a) for a in humans))
    f["Music playing?"] = float(config.music)
    f["Number of agents in scene"] = float(len(humans) + len(animals) + 1)
    return {name: f[name] for name in MANNERSDB_FEATURES}  # the public CSV's column order


def scene_terms(config: SceneConfig) -> dict[str, float]:
    """Extra scene terms for domain norm modifiers (:data:`edd_sim.scene.spec.SCENE_TERMS`).

    * ``seated people``: humans whose posture is ``sitting`` (lying people are not seated).
    * ``people per 10 m2``: humans per 10 m^2 of room floor (width x depth).
    * ``people near robot``: humans within 1.5 m (floor distance) of the robot.
    * ``meeting``: 1 if at least two adults sit and the room has a ``conference_table``.
    """
    robot = config.robot
    humans = [a for a in config.agents[1:] if a.kind in HUMAN_KINDS]
    seated = [a for a in humans if a.posture == "sitting"]
    seated_adults = sum(1 for a in seated if a.kind == "adult")
    area = config.room.width * config.room.depth
    has_table = any(item.kind == "conference_table" for item in config.furniture)
    return {
        "seated people": float(len(seated)),
        "people per 10 m2": 10.0 * len(humans) / area if area > 0 else 0.0,
        "people near robot": float(sum(_distance(robot, a.x, a.y) <= NEAR_ROBOT_M for a in humans)),
        "meeting": float(seated_adults >= 2 and has_table),
    }


__all__ = ["ABSENT_DIRECTION", "ABSENT_DISTANCE", "facing", "rel", "scene_features", "scene_terms"]
