"""Sampling: a DomainSpec and a seed give a SceneConfig.

Stages run in a fixed order — room, camera, furniture, music, people, robot,
lighting — and each draws from its own generator derived from (seed, stage name),
so changing one stage never changes what another draws. Placement is collision-free
on shapely footprints in two layers: *solid* things (furniture, agents) and *flat*
things on the floor (rugs); wall-mounted items (boards, doors, windows) have a third
layer of their own along the walls.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field

import numpy as np
from shapely import affinity
from shapely.geometry import Point, Polygon, box

from edd_sim.scene.assets import furniture_recipes
from edd_sim.scene.render import walls_beside, kelvin_to_rgb, project
from edd_sim.scene.scene_config import Agent, Camera, Furniture, Group, Light, Lighting, Room, SceneConfig
from edd_sim.scene.spec import DomainSpec, FurnitureRule, load_palettes
from edd_sim.errors import EddSimError

ROBOT_RADIUS = 0.3
AGENT_RADIUS = {"adult": 0.24, "child": 0.18, "dog": 0.32, "cat": 0.2, "robot": ROBOT_RADIUS}
ROBOT_RADII = {"pepper": ROBOT_RADIUS, "nao": 0.18, "pr2": 0.47}
ROBOT_HEIGHT = {"pepper": 1.2, "nao": 0.58, "pr2": 1.35}
WALLS = ("south", "north", "west", "east")
ATTEMPTS = 40


def stage_rng(seed: int, stage: str) -> np.random.Generator:
    """The generator of one sampling stage: independent of every other stage."""
    return np.random.default_rng([int(seed), zlib.crc32(stage.encode())])


def _q(value: float, step: float) -> float:
    return round(round(value / step) * step, 4)


def _pick(rng: np.random.Generator, palette: str):
    colours = load_palettes()[palette]
    return colours[int(rng.integers(len(colours)))]


def _uniform(rng: np.random.Generator, span) -> float:
    return float(rng.uniform(span[0], span[1])) if span[1] > span[0] else float(span[0])


def _count(rng: np.random.Generator, span) -> int:
    return int(rng.integers(span[0], span[1] + 1))


def footprint(x: float, y: float, *, yaw: float, depth: float, length: float) -> Polygon:
    """Rotated rectangle: ``depth`` along the heading, ``length`` across it."""
    rect = box(-depth / 2, -length / 2, depth / 2, length / 2)
    return affinity.translate(affinity.rotate(rect, yaw, origin=(0, 0)), x, y)


@dataclass
class Layout:
    """Occupied footprints of one room, by layer."""

    room: Room
    solid: list[Polygon] = field(default_factory=list)
    flat: list[Polygon] = field(default_factory=list)
    wall: list[Polygon] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.inside = box(0.02, 0.02, self.room.width - 0.02, self.room.depth - 0.02)

    def fits(self, shape: Polygon, layer: str = "solid", ignore: tuple[Polygon, ...] = ()) -> bool:
        if layer != "wall" and not self.inside.contains(shape):
            return False
        return not any(shape.intersects(other) for other in getattr(self, layer) if other not in ignore)

    def add(self, shape: Polygon, layer: str = "solid") -> None:
        getattr(self, layer).append(shape)


# ---------------------------------------------------------------- room and camera
def sample_room(spec: DomainSpec, rng: np.random.Generator) -> Room:
    r = spec.room
    return Room(
        width=_q(_uniform(rng, r.width), 0.1), depth=_q(_uniform(rng, r.depth), 0.1), height=_q(_uniform(rng, r.height), 0.1),
        wall_color=_pick(rng, r.wall_palette), floor_color=_pick(rng, r.floor_palette), floor_material=r.floor_material,
    )


def sample_camera(spec: DomainSpec, room: Room, rng: np.random.Generator) -> Camera:
    """An elevated view into the room from a corner (or a corridor's end), as in the datasets."""
    c = spec.camera
    height = _uniform(rng, c.height)
    inset = 0.3
    if c.mount == "end":
        along_x = room.width >= room.depth
        far = bool(rng.integers(2))
        if along_x:
            x, y = (room.width - inset if far else inset), room.depth / 2 + rng.uniform(-0.12, 0.12) * room.depth
        else:
            x, y = room.width / 2 + rng.uniform(-0.12, 0.12) * room.width, (room.depth - inset if far else inset)
        target = np.array([room.width / 2, room.depth / 2])
        if along_x:
            target[0] = room.width * (0.25 if far else 0.75)
        else:
            target[1] = room.depth * (0.25 if far else 0.75)
    else:
        cx, cy = int(rng.integers(2)), int(rng.integers(2))
        x = room.width - inset if cx else inset
        y = room.depth - inset if cy else inset
        target = np.array([room.width / 2, room.depth / 2]) + rng.uniform(-0.1, 0.1, 2) * [room.width, room.depth]
    x += rng.uniform(-c.jitter, c.jitter) * 0.5
    y += rng.uniform(-c.jitter, c.jitter) * 0.5
    x, y = float(np.clip(x, 0.1, room.width - 0.1)), float(np.clip(y, 0.1, room.depth - 0.1))
    height = float(min(height + rng.uniform(-c.jitter, c.jitter) * 0.5, room.height - 0.1))
    heading = np.arctan2(target[1] - y, target[0] - x) + math.radians(rng.uniform(-6, 6))
    pitch = math.radians(_uniform(rng, c.pitch))
    look = (x + math.cos(heading) * math.cos(pitch), y + math.sin(heading) * math.cos(pitch), height - math.sin(pitch))
    return Camera(position=(round(x, 3), round(y, 3), round(height, 3)),
                  look_at=tuple(round(v, 4) for v in look), fovy=round(_uniform(rng, c.fovy), 2))


# ---------------------------------------------------------------- furniture
def _size(rule: FurnitureRule, rng: np.random.Generator) -> tuple[float, float, float]:
    ranges = rule.size or furniture_recipes()[rule.kind].size
    return tuple(_q(_uniform(rng, span), 0.05 if span[0] >= 0.1 else 0.01) for span in ranges)


def _wall_pose(room: Room, wall: str, along: float, off: float) -> tuple[float, float, float]:
    """Centre and inward heading of an item ``off`` metres from ``wall`` at fraction ``along``."""
    if wall == "south":
        return along * room.width, off, 90.0
    if wall == "north":
        return along * room.width, room.depth - off, -90.0
    if wall == "west":
        return off, along * room.depth, 0.0
    return room.width - off, along * room.depth, 180.0


class FurniturePlacer:
    """Places furniture rules in order; remembers items by kind for front/around rules."""

    def __init__(self, spec: DomainSpec, room: Room, camera: Camera, layout: Layout, rng: np.random.Generator):
        self.spec, self.room, self.layout, self.rng = spec, room, layout, rng
        self.hidden_walls = walls_beside(room, camera)
        self.items: list[Furniture] = []
        self.shapes: list[Polygon] = []

    def _colors(self, rule: FurnitureRule):
        recipe = furniture_recipes()[rule.kind]
        return _pick(self.rng, rule.palette or recipe.palette), _pick(self.rng, recipe.accent)

    def _try(self, rule: FurnitureRule, size, pose, ignore: tuple[Polygon, ...] = ()) -> bool:
        recipe = furniture_recipes()[rule.kind]
        length, depth, _ = size
        x, y, yaw = pose
        shape = footprint(x, y, yaw=yaw, depth=depth, length=length)
        layer = "wall" if recipe.wall else ("solid" if recipe.solid else "flat")
        if not self.layout.fits(shape, layer, ignore):
            return False
        if rule.kind == "door":  # keep the floor in front of a door clear
            clearance = footprint(x + math.cos(math.radians(yaw)) * 0.5, y + math.sin(math.radians(yaw)) * 0.5,
                                  yaw=yaw, depth=0.9, length=length)
            if not self.layout.fits(clearance.intersection(self.layout.inside), "solid"):
                return False
            self.layout.add(clearance, "solid")
        self.layout.add(shape, layer)
        color, accent = self._colors(rule)
        self.items.append(Furniture(rule.kind, round(x, 3), round(y, 3), round(yaw % 360, 2), size, color, accent))
        self.shapes.append(shape)
        return True

    def place(self, rule: FurnitureRule) -> None:
        count = _count(self.rng, rule.count)
        if rule.place == "cluster":
            self._cluster(rule, count)
        elif rule.place in ("front", "around"):
            targets = [i for i, item in enumerate(self.items) if item.kind == rule.target]
            for t in targets:
                (self._front if rule.place == "front" else self._around)(rule, t, count)
        else:
            for _ in range(count):
                self._single(rule)

    def _single(self, rule: FurnitureRule) -> None:
        rng, room = self.rng, self.room
        for _ in range(ATTEMPTS):
            size = _size(rule, rng)
            length, depth, _ = size
            if rule.place in ("wall", "row", "corner"):
                walls = WALLS
                if rule.place == "row":  # along the long walls
                    walls = ("south", "north") if room.width >= room.depth else ("west", "east")
                if furniture_recipes()[rule.kind].wall:  # not on walls seen edge-on
                    walls = tuple(w for w in walls if w not in self.hidden_walls) or walls
                wall = walls[int(rng.integers(len(walls)))]
                span = room.width if wall in ("south", "north") else room.depth
                margin = (length / 2 + 0.05) / span
                if margin >= 0.5:
                    continue
                along = rng.choice([margin, 1 - margin]) if rule.place == "corner" else rng.uniform(margin, 1 - margin)
                pose = _wall_pose(room, wall, along, depth / 2 + 0.03)
            elif rule.place == "center":
                yaw = float(rng.choice([0.0, 90.0, 180.0, 270.0]))
                pose = (room.width * rng.uniform(0.4, 0.6), room.depth * rng.uniform(0.4, 0.6), yaw)
            else:  # anywhere, floor
                yaw = float(rng.choice([0.0, 90.0, 180.0, 270.0]) + rng.uniform(-8, 8))
                pose = (rng.uniform(0, room.width), rng.uniform(0, room.depth), yaw)
            if self._try(rule, size, pose):
                return

    def _cluster(self, rule: FurnitureRule, count: int) -> None:
        """Open-plan desk clusters: rows of desks side by side, two rows back to back."""
        rng, room = self.rng, self.room
        left = count
        while left > 0:
            per_row = int(min(left, rng.integers(1, 4)))
            rows = 2 if left >= 2 * per_row and rng.random() < 0.8 else 1
            size = _size(rule, rng)
            length, depth, _ = size
            for _ in range(ATTEMPTS):
                yaw0 = float(rng.choice([0.0, 90.0]))
                cx, cy = rng.uniform(0, room.width), rng.uniform(0, room.depth)
                block = footprint(cx, cy, yaw=yaw0, depth=depth * rows + 1.6,
                                  length=length * per_row + 0.2)  # chairs' room
                if self.layout.fits(block):
                    break
            else:
                return
            heading = np.array([math.cos(math.radians(yaw0)), math.sin(math.radians(yaw0))])
            across = np.array([-heading[1], heading[0]])
            for r in range(rows):
                yaw = yaw0 if r == 0 else yaw0 + 180
                offset = -depth / 2 if rows == 2 and r == 0 else (depth / 2 if rows == 2 else 0.0)
                for i in range(per_row):
                    centre = np.array([cx, cy]) + heading * offset + across * (i - (per_row - 1) / 2) * length
                    self._try(rule, size, (float(centre[0]), float(centre[1]), yaw))
            left -= per_row * rows

    def _front(self, rule: FurnitureRule, target: int, count: int) -> None:
        item = self.items[target]
        size = _size(rule, self.rng)
        heading = np.array([math.cos(math.radians(item.yaw)), math.sin(math.radians(item.yaw))])
        across = np.array([-heading[1], heading[0]])
        for i in range(count):
            shift = (i - (count - 1) / 2) * (item.size[0] / max(count, 1))
            centre = np.array([item.x, item.y]) + heading * (item.size[1] / 2 + size[1] / 2 + 0.12) + across * shift
            self._try(rule, size, (float(centre[0]), float(centre[1]), item.yaw + 180), ignore=(self.shapes[target],))

    def _around(self, rule: FurnitureRule, target: int, count: int) -> None:
        """Chairs along a table's long sides (and ends when many), facing the table."""
        item = self.items[target]
        size = _size(rule, self.rng)
        length, depth = item.size[0], item.size[1]
        heading = np.array([math.cos(math.radians(item.yaw)), math.sin(math.radians(item.yaw))])
        across = np.array([-heading[1], heading[0]])
        per_side = max(1, min((count + 1) // 2, int(length / 0.65)))
        seats = []
        for side in (-1, 1):
            for i in range(per_side):
                along = (i + 0.5) / per_side - 0.5
                seats.append((heading * side * (depth / 2 + size[1] / 2 + 0.05) + across * along * length, item.yaw + (180 if side > 0 else 0)))
        for end in (-1, 1):
            seats.append((across * end * (length / 2 + size[1] / 2 + 0.05), item.yaw + 90 + (180 if end > 0 else 0)))
        for offset, yaw in seats[:count]:
            centre = np.array([item.x, item.y]) + offset
            self._try(rule, size, (float(centre[0]), float(centre[1]), yaw), ignore=(self.shapes[target],))


SPEAKER = FurnitureRule("speaker", (1, 1), "wall", palette="office_grey")


def sample_furniture(spec: DomainSpec, room: Room, *, camera: Camera, layout: Layout,
                     seed: int) -> tuple[list[Furniture], bool]:
    rng = stage_rng(seed, "furniture")
    placer = FurniturePlacer(spec, room, camera, layout, rng)
    doors = FurnitureRule("door", spec.room.doors, "wall")
    windows = FurnitureRule("window", spec.room.windows, "wall")
    for rule in (doors, windows, *spec.furniture):
        placer.place(rule)
    music = bool(stage_rng(seed, "music").random() < spec.music)
    if music:  # a visible music source
        placer.rng = stage_rng(seed, "music")
        before = len(placer.items)
        placer.place(SPEAKER)
        music = len(placer.items) > before
    return placer.items, music


# ---------------------------------------------------------------- people and pets
def seats_of(furniture: list[Furniture]) -> list[tuple[int, float, float, float, float]]:
    """(furniture index, x, y, yaw, seat height) of every seat."""
    seats = []
    recipes = furniture_recipes()
    for i, item in enumerate(furniture):
        recipe = recipes[item.kind]
        length, depth = item.size[0], item.size[1]
        c, s = math.cos(math.radians(item.yaw)), math.sin(math.radians(item.yaw))
        for k in range(recipe.seats):
            along = ((k + 0.5) / recipe.seats - 0.5) * length * 0.85
            fx = 0.1 * depth
            seats.append((i, item.x + c * fx - s * along, item.y + s * fx + c * along, item.yaw, recipe.seat_height))
    return seats


def _appearance(spec: DomainSpec, kind: str, rng: np.random.Generator) -> dict:
    p = spec.population
    if kind in ("dog", "cat"):
        fur = "dog_fur" if kind == "dog" else "cat_fur"
        height = _uniform(rng, (0.4, 0.62) if kind == "dog" else (0.22, 0.3))
        return {"height": _q(height, 0.02), "top": _pick(rng, fur), "bottom": _pick(rng, fur)}
    span = p.height_adult if kind == "adult" else p.height_child
    return {"height": _q(_uniform(rng, span), 0.02), "skin": _pick(rng, "skin"), "hair": _pick(rng, "hair"),
            "top": _pick(rng, p.clothes_palette), "bottom": _pick(rng, "trousers")}


def _free_point(layout: Layout, radius: float, rng: np.random.Generator, room: Room):
    for _ in range(ATTEMPTS):
        x, y = rng.uniform(0, room.width), rng.uniform(0, room.depth)
        shape = Point(x, y).buffer(radius, quad_segs=6)
        if layout.fits(shape):
            return float(x), float(y), shape
    return None


def sample_people(spec: DomainSpec, room: Room, *, furniture: list[Furniture], layout: Layout, seed: int):
    """Adults, children and pets: a group formation, seated people, people standing about."""
    rng = stage_rng(seed, "people")
    p = spec.population
    n_adults, n_children = _count(rng, p.adults), _count(rng, p.children)
    n_dogs, n_cats = _count(rng, p.dogs), _count(rng, p.cats)
    humans = ["adult"] * n_adults + ["child"] * n_children
    agents: list[Agent] = []
    groups: list[Group] = []

    g = p.group
    if humans and rng.random() < g.prob and len(humans) >= g.size[0]:
        size = min(_count(rng, g.size), len(humans))
        radius = _q(_uniform(rng, g.radius), 0.05)
        formation = g.formation[int(rng.integers(len(g.formation)))]
        arc = 2 * math.pi if formation == "circle" else math.pi
        # Wide enough that neighbours (angles jittered by up to 0.1 rad) never touch.
        step = arc / size - 0.2
        radius = max(radius, _q((2 * AGENT_RADIUS["adult"] + 0.02) / (2 * math.sin(step / 2)) + 0.025, 0.05))
        for _ in range(ATTEMPTS):
            cx, cy = rng.uniform(0, room.width), rng.uniform(0, room.depth)
            start = rng.uniform(0, 2 * math.pi)
            angles = start + (np.arange(size) + 0.5) * arc / size + rng.uniform(-0.1, 0.1, size)
            spots = [(cx + radius * math.cos(a), cy + radius * math.sin(a)) for a in angles]
            shapes = [Point(x, y).buffer(AGENT_RADIUS[humans[i]], quad_segs=6) for i, (x, y) in enumerate(spots)]
            if all(layout.fits(s) for s in shapes) and layout.fits(Point(cx, cy).buffer(0.1)):
                for i, ((x, y), shape) in enumerate(zip(spots, shapes)):
                    layout.add(shape)
                    yaw = math.degrees(math.atan2(cy - y, cx - x))
                    agents.append(Agent(humans[i], round(x, 3), round(y, 3), round(yaw % 360, 2), group=0,
                                        **_appearance(spec, humans[i], rng)))
                groups.append(Group(round(cx, 3), round(cy, 3), radius, formation))
                humans = humans[size:]
                break

    seats = seats_of(furniture)
    rng.shuffle(seats)
    seat_kinds = {i: furniture[i].kind for i, *_ in seats}
    def place_free(kind: str) -> None:  # standing humans and animals: anywhere free, facing anywhere
        spot = _free_point(layout, AGENT_RADIUS[kind], rng, room)
        if spot is not None:
            x, y, shape = spot
            layout.add(shape)
            agents.append(Agent(kind, round(x, 3), round(y, 3), round(rng.uniform(0, 360), 2),
                                **_appearance(spec, kind, rng)))

    for kind in humans:
        sits = seats and rng.random() < (p.seated if kind == "adult" else p.seated / 2)
        if sits:
            index, x, y, yaw, seat_h = seats.pop()
            lying = seat_kinds[index] == "sofa" and rng.random() < 0.15
            agents.append(Agent(kind, round(x, 3), round(y, 3), round(yaw % 360, 2), posture="lying" if lying else "sitting",
                                seat=index, seat_height=seat_h, **_appearance(spec, kind, rng)))
        else:
            place_free(kind)
    for kind in ["dog"] * n_dogs + ["cat"] * n_cats:
        place_free(kind)
    return agents, groups


# ---------------------------------------------------------------- the robot
def in_view(camera: Camera, x: float, *, y: float, z: float = 0.7, margin: float = 0.06) -> bool:
    """Whether the point (x, y, z) lies in front of ``camera`` and inside its frame, ``margin`` (a fraction) from each edge."""
    u, v, depth = project(camera, 16, height=9, points=np.array([[x, y, z]]))[0]
    return depth > 0.8 and 16 * margin <= u <= 16 * (1 - margin) and 9 * margin <= v <= 9 * (1 - margin)


def place_robot(spec: DomainSpec, agents: list[Agent], *, groups: list[Group], layout: Layout, camera: Camera,
                room: Room, seed: int) -> Agent | None:
    """Put the robot where the spec's placement mix says: near a person, in or facing a group, ..."""
    rng = stage_rng(seed, "robot")
    rule = spec.robot
    modes = list(rule.placement)
    probs = np.array([rule.placement[m] for m in modes])
    humans = [a for a in agents if a.kind in ("adult", "child")]
    standing = [a for a in humans if a.posture == "standing"]
    height = ROBOT_HEIGHT.get(rule.model, 1.2)
    for attempt in range(ATTEMPTS * 2):
        mode = modes[int(rng.choice(len(modes), p=probs))] if attempt < ATTEMPTS else "free"
        d = _uniform(rng, rule.distance)
        if mode == "in_group" and groups:
            group = groups[0]
            x, y, yaw = group.cx, group.cy, rng.uniform(0, 360)
        elif mode == "facing_group" and groups:
            group = groups[0]
            angle = rng.uniform(0, 2 * math.pi)
            r = group.radius + rng.uniform(0.4, max(0.5, min(d, 3.5)))
            x, y = group.cx + r * math.cos(angle), group.cy + r * math.sin(angle)
            yaw = math.degrees(math.atan2(group.cy - y, group.cx - x)) + rng.uniform(-20, 20)
        elif mode == "near_human" and humans:
            h = humans[int(rng.integers(len(humans)))]
            angle = rng.uniform(0, 2 * math.pi)
            x, y = h.x + d * math.cos(angle), h.y + d * math.sin(angle)
            toward = math.degrees(math.atan2(h.y - y, h.x - x))
            yaw = toward + rng.uniform(-25, 25) if rng.random() < 0.6 else rng.uniform(0, 360)
        elif mode == "behind_human" and standing:
            h = standing[int(rng.integers(len(standing)))]
            back = math.radians(h.yaw + 180 + rng.uniform(-30, 30))
            x, y = h.x + d * math.cos(back), h.y + d * math.sin(back)
            yaw = math.degrees(math.atan2(h.y - y, h.x - x)) + rng.uniform(-15, 15)
        else:
            x, y, yaw = rng.uniform(0, room.width), rng.uniform(0, room.depth), rng.uniform(0, 360)
        shape = Point(x, y).buffer(ROBOT_RADII.get(rule.model, ROBOT_RADIUS), quad_segs=6)
        if layout.fits(shape) and in_view(camera, x, y=y, z=height / 2):
            layout.add(shape)
            return Agent("robot", round(float(x), 3), round(float(y), 3), round(float(yaw) % 360, 2), height=height,
                         model=rule.model, top=(0.93, 0.93, 0.92), bottom=(0.55, 0.56, 0.58))
    return None


# ---------------------------------------------------------------- lighting
def sample_lighting(spec: DomainSpec, room: Room, seed: int) -> Lighting:
    rng = stage_rng(seed, "lighting")
    rule = spec.lighting
    tint = np.array(kelvin_to_rgb(_uniform(rng, rule.color_temperature)))
    ambient = tuple(round(float(v), 4) for v in tint * _uniform(rng, rule.ambient))
    azimuth, elevation = rng.uniform(0, 2 * math.pi), math.radians(rng.uniform(40, 70))
    direction = (-math.cos(elevation) * math.cos(azimuth), -math.cos(elevation) * math.sin(azimuth), -math.sin(elevation))
    lights = [Light("directional", tuple(round(float(v), 4) for v in tint * _uniform(rng, rule.sun)),
                    direction=tuple(round(v, 4) for v in direction))]
    for _ in range(_count(rng, rule.lamps)):
        position = (rng.uniform(0.2, 0.8) * room.width, rng.uniform(0.2, 0.8) * room.depth, room.height - 0.2)
        lights.append(Light("point", tuple(round(float(v), 4) for v in tint * rng.uniform(1.5, 3.0)),
                            position=tuple(round(float(v), 3) for v in position)))
    return Lighting(ambient, tuple(lights))


# ---------------------------------------------------------------- the whole scene
class SamplingError(EddSimError, RuntimeError):
    pass


PEOPLE_ATTEMPTS = 4


def retry_seed(seed: int, attempt: int) -> int:
    """The people and robot stages' seed for a scene's ``attempt``-th redraw (attempt 0 is ``seed``)."""
    return int(np.random.SeedSequence([int(seed), 0x9E0F1E, int(attempt)]).generate_state(1)[0])


def sample_scene(spec: DomainSpec, seed: int) -> SceneConfig:
    """Draw one scene of a domain: room, camera, furniture, people, robot, lighting (and the spec's camera
    look, carried as it is).

    Args:
        spec: The domain's spec (:func:`edd_sim.get_spec`).
        seed: The scene's seed; the same spec and seed give the same config.

    Returns:
        A frozen, JSON-serialisable :class:`SceneConfig`.

    Raises:
        SamplingError: The spec leaves the robot no free place in view of the camera.
    """
    room = sample_room(spec, stage_rng(seed, "room"))
    camera = sample_camera(spec, room, stage_rng(seed, "camera"))
    layout = Layout(room)
    layout.add(Point(camera.position[0], camera.position[1]).buffer(0.7))  # keep the lens clear
    furniture, music = sample_furniture(spec, room, camera=camera, layout=layout, seed=seed)
    robot, placed = None, layout
    for attempt in range(PEOPLE_ATTEMPTS):  # a crowd can leave the robot no room: draw the people again
        placed = Layout(room, list(layout.solid), list(layout.flat), list(layout.wall))
        people_seed = seed if attempt == 0 else retry_seed(seed, attempt)  # attempt 0: scenes as they always were
        agents, groups = sample_people(spec, room, furniture=furniture, layout=placed, seed=people_seed)
        robot = place_robot(spec, agents, groups=groups, layout=placed, camera=camera, room=room, seed=people_seed)
        if robot is not None:
            break
    if robot is None:
        raise SamplingError(f"{spec.domain} seed {seed}: no free place for the robot in view of the camera "
                            f"({PEOPLE_ATTEMPTS} draws of the people)")
    work_radius = round(float(stage_rng(seed, "work-radius").uniform(0.5, 3.0)), 3)
    return SceneConfig(
        domain=spec.domain, seed=int(seed), room=room, furniture=tuple(furniture), agents=(robot, *agents),
        groups=tuple(groups), music=music, work_radius=work_radius, lighting=sample_lighting(spec, room, seed),
        camera=camera, look=spec.look,
    )


def scene_seed(base_seed: int, domain: str, index: int) -> int:
    """The seed of the ``index``-th scene of ``domain`` in a dataset made with ``base_seed``."""
    return int(np.random.SeedSequence([int(base_seed), zlib.crc32(domain.encode()), int(index)]).generate_state(1)[0])
