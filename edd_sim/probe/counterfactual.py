"""Counterfactual pairs: change the environment or the social arrangement, keep the other.

* **Environment swap** (:func:`environment_swap`): the same social arrangement — every
  agent's pose relative to the robot, the groups relative to the robot, the music flag and
  the work radius — in another domain's room. The target domain's room, camera, furniture
  and lighting are sampled with the swap's seed, then the whole arrangement is moved
  rigidly (one rotation about the robot and one translation) to a collision-free place
  where the camera sees every agent (when no such place exists after many tries, the place
  where the camera sees the most agents, the robot always; if the robot cannot be placed in
  view at all, the room is drawn again with a derived seed).

  **Seated agents** (posture ``sitting``/``lying``) sit on a particular seat of the source
  room and cannot be moved rigidly into another room, so an arrangement holds only the
  standing agents: :func:`standing_arrangement` drops the others, and
  :func:`environment_swap` applies it. :func:`pairs` records the standing-only source scene
  as side *a*, so both sides of an environment pair hold the same agents.
* **Social swap** (:func:`social_swap`): the same room — room, furniture, camera, lighting
  and music identical — with the people, the robot and the work radius sampled again with
  another seed (the sampler's people, robot and work-radius stages, on the source room's
  furniture layout).

The norm model and the raters' response model give each pair's true change of every action's
expected label: ``norm_scores(b, spec_b) - norm_scores(a, spec_a)`` (:func:`true_change`; the
exact expectation of the label, as generate writes it, :func:`edd_sim.sim.appropriateness.norm_scores`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from shapely.geometry import Point

from edd_sim.constants import ACTIONS
from edd_sim.scene.scene_config import Agent, SceneConfig
from edd_sim.scene.spec import DomainSpec, get_spec
from edd_sim.errors import EddSimError

KINDS = ("environment", "social")
PLACE_ATTEMPTS = 400
ROOM_ATTEMPTS = 8
TRIM_RADII = (6.0, 4.0, 3.0, 2.0, 0.0)  # metres; 0 keeps the robot alone
SEATED = ("sitting", "lying")


class CounterfactualError(EddSimError, RuntimeError):
    pass


# ---------------------------------------------------------------- geometry
def relative_poses(config: SceneConfig) -> list[tuple[float, float, float]]:
    """(x, y, yaw) of every agent in the robot's frame (x ahead of the robot, y to its left, yaw in [0, 360))."""
    robot = config.robot
    c, s = math.cos(math.radians(robot.yaw)), math.sin(math.radians(robot.yaw))
    poses = []
    for a in config.agents:
        dx, dy = a.x - robot.x, a.y - robot.y
        poses.append((c * dx + s * dy, -s * dx + c * dy, (a.yaw - robot.yaw) % 360.0))
    return poses


def _radius(agent: Agent) -> float:
    from edd_sim.scene.sampling import AGENT_RADIUS, ROBOT_RADII

    return ROBOT_RADII.get(agent.model, AGENT_RADIUS["robot"]) if agent.kind == "robot" else AGENT_RADIUS[agent.kind]


def layout_of(config: SceneConfig):
    """The sampler's :class:`~edd_sim.scene.sampling.Layout` of ``config``'s room: the camera's clear
    zone and every furniture footprint (with a door's clear floor), as sampling left it."""
    from edd_sim.scene.assets import furniture_recipes
    from edd_sim.scene.sampling import Layout, footprint

    layout = Layout(config.room)
    layout.add(Point(config.camera.position[0], config.camera.position[1]).buffer(0.7))
    recipes = furniture_recipes()
    for item in config.furniture:
        recipe = recipes[item.kind]
        length, depth, _ = item.size
        if item.kind == "door":
            yaw = math.radians(item.yaw)
            clearance = footprint(item.x + math.cos(yaw) * 0.5, item.y + math.sin(yaw) * 0.5, yaw=item.yaw, depth=0.9,
                                  length=length)
            layout.add(clearance.intersection(layout.inside), "solid")
        layer = "wall" if recipe.wall else ("solid" if recipe.solid else "flat")
        layout.add(footprint(item.x, item.y, yaw=item.yaw, depth=depth, length=length), layer)
    return layout


def standing_arrangement(config: SceneConfig) -> SceneConfig:
    """``config`` without its seated (sitting or lying) agents: what an environment swap can move."""
    agents = tuple(a for a in config.agents[1:] if a.posture not in SEATED)
    return config.replace(agents=(config.agents[0], *agents))


def nearby_arrangement(config: SceneConfig, radius: float) -> SceneConfig:
    """``config`` with only the agents within ``radius`` metres (floor distance) of the robot."""
    robot = config.robot
    agents = tuple(a for a in config.agents[1:] if math.hypot(a.x - robot.x, a.y - robot.y) <= radius)
    return config.replace(agents=(robot, *agents))


# ---------------------------------------------------------------- environment swap
def _derived(seed: int, purpose: str, k: int) -> int:
    from edd_sim.probe.shifts import derived_seed

    return derived_seed(seed, purpose, k)


def _transform(config: SceneConfig, theta: float, ox: float, oy: float):
    """Agents and groups of ``config`` rotated by ``theta`` degrees about the robot, robot moved to (ox, oy)."""
    robot = config.robot
    c, s = math.cos(math.radians(theta)), math.sin(math.radians(theta))

    def move(x: float, y: float) -> tuple[float, float]:
        dx, dy = x - robot.x, y - robot.y
        return ox + c * dx - s * dy, oy + s * dx + c * dy

    agents = tuple(dataclasses.replace(a, x=move(a.x, a.y)[0], y=move(a.x, a.y)[1], yaw=(a.yaw + theta) % 360.0)
                   for a in config.agents)
    groups = tuple(dataclasses.replace(g, cx=move(g.cx, g.cy)[0], cy=move(g.cx, g.cy)[1]) for g in config.groups)
    return agents, groups


def _place(arrangement: SceneConfig, room, camera, layout, rng: np.random.Generator):
    """(agents, groups, number in view) of the best rigid placement found, or None."""
    from edd_sim.scene.sampling import in_view

    robot = arrangement.robot
    radii = np.array([_radius(a) for a in arrangement.agents])
    rel = np.array([(a.x - robot.x, a.y - robot.y) for a in arrangement.agents])
    centres = np.array([(g.cx - robot.x, g.cy - robot.y) for g in arrangement.groups]).reshape(-1, 2)
    best = None
    for _ in range(PLACE_ATTEMPTS):
        theta = float(rng.uniform(0, 360))
        c, s = math.cos(math.radians(theta)), math.sin(math.radians(theta))
        rot = rel @ np.array([[c, s], [-s, c]])
        lo = (rot - radii[:, None]).min(axis=0) - 0.03
        hi = (rot + radii[:, None]).max(axis=0) + 0.03
        span_x, span_y = (-lo[0], room.width - hi[0]), (-lo[1], room.depth - hi[1])
        if span_x[0] > span_x[1] or span_y[0] > span_y[1]:
            continue
        ox, oy = float(rng.uniform(*span_x)), float(rng.uniform(*span_y))
        points = rot + [ox, oy]
        if not all(layout.fits(Point(x, y).buffer(r, quad_segs=6)) for (x, y), r in zip(points, radii)):
            continue
        group_points = centres @ np.array([[c, s], [-s, c]]) + [ox, oy]
        if not all(layout.fits(Point(x, y).buffer(0.1)) for x, y in group_points):
            continue
        seen = [in_view(camera, x, y=y, z=a.height / 2) for (x, y), a in zip(points, arrangement.agents)]
        if not seen[0]:
            continue
        if best is None or sum(seen) > best[2]:
            agents, groups = _transform(arrangement, theta, ox, oy)
            best = (agents, groups, sum(seen))
            if all(seen):
                break
    return best


def environment_swap(config_a: SceneConfig, domain_b: str | DomainSpec, seed: int) -> SceneConfig:
    """``config_a``'s standing arrangement in a room of ``domain_b`` sampled with ``seed``.

    The result's room, camera, furniture and lighting are ``domain_b``'s for ``seed`` (or a
    derived seed, recorded in ``seed``, when the arrangement does not fit that room); its
    agents are ``standing_arrangement(config_a)``'s moved rigidly; its groups are moved
    with them; music and work radius are ``config_a``'s. When ``config_a`` plays music the
    room gets a speaker where one fits (the music flag is kept either way)."""
    from edd_sim.scene.sampling import Layout, sample_camera, sample_furniture, sample_lighting, sample_room, stage_rng

    spec_b = get_spec(domain_b) if isinstance(domain_b, str) else domain_b
    arrangement = standing_arrangement(config_a)
    furnish = dataclasses.replace(spec_b, music=1.0 if config_a.music else 0.0)
    best = None
    n = len(arrangement.agents)
    for k in range(ROOM_ATTEMPTS):
        s = int(seed) if k == 0 else _derived(seed, "environment-swap", k)
        room = sample_room(spec_b, stage_rng(s, "room"))
        camera = sample_camera(spec_b, room, stage_rng(s, "camera"))
        layout = Layout(room)
        layout.add(Point(camera.position[0], camera.position[1]).buffer(0.7))
        furniture, _ = sample_furniture(furnish, room, camera=camera, layout=layout, seed=s)
        placed = _place(arrangement, room, camera, layout, stage_rng(s, "environment-swap"))
        if placed is not None and (best is None or placed[2] > best[0][2]):
            best = (placed, s, room, camera, furniture)
        if best is not None and best[0][2] == n:
            break
    if best is None:
        raise CounterfactualError(f"environment swap of {config_a.domain} seed {config_a.seed} into {spec_b.domain}: "
                                  f"no collision-free place in view for the arrangement in {ROOM_ATTEMPTS} rooms")
    (agents, groups, _), s, room, camera, furniture = best
    return SceneConfig(
        domain=spec_b.domain, seed=s, room=room, furniture=tuple(furniture), agents=agents, groups=groups,
        music=config_a.music, work_radius=config_a.work_radius, lighting=sample_lighting(spec_b, room, s), camera=camera,
        look=spec_b.look,
    )


# ---------------------------------------------------------------- social swap
def social_swap(config_a: SceneConfig, seed: int, spec: DomainSpec | None = None) -> SceneConfig:
    """``config_a``'s room (room, furniture, camera, lighting, music) with people, robot and work
    radius sampled again with ``seed`` (or a derived seed, recorded in ``seed``, when the robot
    finds no place)."""
    from edd_sim.scene.sampling import place_robot, sample_people, stage_rng

    spec = spec or get_spec(config_a.domain)
    furniture = list(config_a.furniture)
    for k in range(ROOM_ATTEMPTS):
        s = int(seed) if k == 0 else _derived(seed, "social-swap", k)
        layout = layout_of(config_a)
        agents, groups = sample_people(spec, config_a.room, furniture=furniture, layout=layout, seed=s)
        robot = place_robot(spec, agents, groups=groups, layout=layout, camera=config_a.camera, room=config_a.room,
                            seed=s)
        if robot is not None:
            work_radius = round(float(stage_rng(s, "work-radius").uniform(0.5, 3.0)), 3)
            return config_a.replace(seed=s, agents=(robot, *agents), groups=tuple(groups), work_radius=work_radius)
    raise CounterfactualError(f"social swap of {config_a.domain} seed {config_a.seed}: no place for the robot "
                              f"in {ROOM_ATTEMPTS} arrangements")


# ---------------------------------------------------------------- pairs
def true_change(config_a: SceneConfig, config_b: SceneConfig, *, spec_a: DomainSpec | None = None,
                spec_b: DomainSpec | None = None) -> np.ndarray:
    """(9,) change of each action's expected label from ``a`` to ``b`` (ACTIONS order)."""
    from edd_sim.labels.norm_model import norm_scores

    spec_a = spec_a or get_spec(config_a.domain)
    spec_b = spec_b or get_spec(config_b.domain)
    return norm_scores(config_b, spec_b) - norm_scores(config_a, spec_a)


@dataclass(frozen=True)
class Pair:
    kind: str  # environment | social
    index: int  # position among the pairs of its kind
    a: SceneConfig
    b: SceneConfig
    true_change: dict[str, float]  # action -> expected label of b minus that of a

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "index": self.index, "domain_a": self.a.domain, "domain_b": self.b.domain,
                "a": self.a.to_dict(), "b": self.b.to_dict(), "true_change": dict(self.true_change)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Pair":
        return cls(data["kind"], int(data["index"]), SceneConfig.from_dict(data["a"]), SceneConfig.from_dict(data["b"]),
                   {k: float(v) for k, v in data["true_change"].items()})


def _pair(kind: str, index: int, a: SceneConfig, b: SceneConfig) -> Pair:
    change = true_change(a, b)
    return Pair(kind, index, a, b, dict(zip(ACTIONS, np.round(change, 6).tolist())))


def _environment_pair(index: int, source: SceneConfig, target: str, seed: int) -> Pair:
    """The environment pair of ``source``: its standing arrangement, trimmed to the agents near the
    robot (within each of ``TRIM_RADII`` in turn) when the whole of it fits no room of ``target``."""
    arrangement = standing_arrangement(source)
    tried = -1
    for radius in (None, *TRIM_RADII):
        a = arrangement if radius is None else nearby_arrangement(arrangement, radius)
        if len(a.agents) == tried:
            continue  # trimming removed no one: this arrangement failed already
        tried = len(a.agents)
        try:
            return _pair("environment", index, a, environment_swap(a, target, seed))
        except CounterfactualError:
            continue
    raise CounterfactualError(f"environment swap of {source.domain} seed {source.seed} into {target}: the robot "
                              "alone finds no place in view")


def pairs(domains: Sequence[str], n: int, *, seed: int, kinds: Sequence[str] = KINDS,
          targets: Sequence[str] | None = None) -> list[Pair]:
    """``n`` pairs of each kind; pair ``i``'s source is scene ``i`` of ``domains[i % len(domains)]``
    (the scene :func:`edd_sim.data.generate.generate` would make with ``seed``).

    Environment swaps move the source's standing arrangement (side *a*, see
    :func:`standing_arrangement`; trimmed to the agents within 6, 4, 3, 2 m of the robot, or
    the robot alone, when the whole of it fits no room of the target, as a large office's
    arrangement may not fit a living room) into a room of another domain drawn from ``targets``
    (default: the other ``domains``, or every other domain with a spec when only one is
    given). Social swaps keep the source's room. Order: for each ``i``, its pair of each kind."""
    from edd_sim.scene.sampling import sample_scene, scene_seed, stage_rng
    from edd_sim.scene.spec import spec_files

    unknown = [k for k in kinds if k not in KINDS]
    if unknown or not domains or n < 1:
        raise EddSimError(f"pairs: need domains, n >= 1 and kinds from {', '.join(KINDS)}; got "
                         f"domains={list(domains)}, n={n}, kinds={list(kinds)}")
    pool = list(targets) if targets else (list(domains) if len(set(domains)) > 1 else list(spec_files()))
    rng = stage_rng(seed, "counterfactual-targets")
    out: list[Pair] = []
    for i in range(n):
        domain = domains[i % len(domains)]
        a = sample_scene(get_spec(domain), scene_seed(seed, domain, i))
        others = [d for d in pool if d != domain] or pool
        target = others[int(rng.integers(len(others)))]
        for kind in kinds:
            if kind == "environment":
                out.append(_environment_pair(i, a, target, _derived(seed, f"environment:{target}", i)))
            else:
                out.append(_pair(kind, i, a, social_swap(a, _derived(seed, "social", i))))
    return out


# ---------------------------------------------------------------- rendering pairs
def _pair_scene(domain: str, index: int, seed: int, table: dict, spec: DomainSpec):
    """:func:`edd_sim.data.generate.generate`'s ``scene_fn`` for one side of the pairs of ``domain``: the scene
    ``table`` holds, labelled by ``spec`` (the domain's, resolved by the process that made the jobs)."""
    return SceneConfig.from_dict(table[(domain, index)]), spec


def render_pairs(pair_list: Sequence[Pair], out: str | Path, *, width: int = 256, height: int = 144, workers: int = 1,
                 robot: str = "Pepper", progress: bool = True) -> Path:
    """Render both sides of every pair as datasets in the real layout and write ``OUT/pairs.json``.

    ``OUT/<kind>/a`` and ``OUT/<kind>/b`` are dataset roots (read them with
    :func:`edd_sim.data.dataset.load_dataset`); a side's images are numbered per domain in pair
    order. ``pairs.json`` lists every pair's kind, index, both image ids, both domains and the
    true change, so a probe can match predictions on a and b. The scene labels (and raters)
    come from each side's own domain norms."""
    import hashlib
    import json

    from edd_sim.data.generate import generate
    from edd_sim.data.scene_jobs import pool_size
    from edd_sim.io import write_json

    out = Path(out)
    digest = hashlib.sha256(json.dumps([p.to_dict() for p in pair_list], sort_keys=True).encode()).hexdigest()
    dataset_seed = int(digest[:8], 16)  # a different pair list cannot resume this folder (generate checks the seed)
    records = [{"kind": p.kind, "index": p.index, "domain_a": p.a.domain, "domain_b": p.b.domain,
                "true_change": dict(p.true_change)} for p in pair_list]
    for kind in sorted({p.kind for p in pair_list}):
        chosen = [(i, p) for i, p in enumerate(pair_list) if p.kind == kind]
        for side in ("a", "b"):
            by_domain: dict[str, list[int]] = {}
            table: dict[tuple[str, int], dict] = {}
            for i, p in chosen:
                config = getattr(p, side)
                ids = by_domain.setdefault(config.domain, [])
                table[(config.domain, len(ids))] = config.to_dict()
                records[i][f"image_{side}"] = f"{robot}_{config.domain}_{len(ids)}"
                records[i][f"root_{side}"] = f"{kind}/{side}"
                ids.append(i)
            for domain, ids in by_domain.items():
                # one generate call per (kind, side, domain)
                generate([domain], len(ids), seed=dataset_seed, out=out / kind / side, width=width, height=height,
                         workers=pool_size(len(ids), workers), robot=robot, progress=progress,
                         scene_fn=partial(_pair_scene, table={k: v for k, v in table.items() if k[0] == domain},
                                          spec=get_spec(domain)))
    write_json(out / "pairs.json", {"pairs": records, "size": [width, height], "robot": robot})
    return out


__all__ = [
    "CounterfactualError", "Pair", "environment_swap", "layout_of", "pairs", "relative_poses", "render_pairs",
    "social_swap", "standing_arrangement", "true_change",
]
