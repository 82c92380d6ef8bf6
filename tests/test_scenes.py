"""The scene generator: specs, sampling, assets and SAPIEN rendering."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from shapely.geometry import Point

from edd_sim.scene.assets import furniture_recipes
from edd_sim.labels.features import scene_features
from edd_sim.scene.render import Renderer, project
from edd_sim.scene.sampling import AGENT_RADIUS, footprint, sample_scene, scene_seed
from edd_sim.scene.scene_config import SceneConfig
from edd_sim.scene.spec import SpecError, get_spec, load_sequences, load_spec, spec_files
from tests.scene_builders import agent, scene

DOMAINS = list(spec_files())
SEEDS = range(12)


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(256, 144)


def test_the_six_paper_domains_have_specs_and_orders():
    assert {"Home", "BigOffice-2", "BigOffice-3", "Hallway", "MeetingRoom", "SmallOffice"} <= set(DOMAINS)
    orders = load_sequences()
    assert set(orders) == {"default", "complexity-up", "complexity-down", "contrast-a", "contrast-b"}
    assert orders["default"] == ("Home", "BigOffice-2", "BigOffice-3", "Hallway", "MeetingRoom", "SmallOffice")
    assert all(sorted(o) == sorted(orders["default"]) for o in orders.values())


@pytest.mark.parametrize("domain", DOMAINS)
def test_same_seed_same_config_and_json_round_trip(domain):
    spec = get_spec(domain)
    a, b = sample_scene(spec, 7), sample_scene(spec, 7)
    assert a == b
    assert SceneConfig.from_json(a.to_json()) == a
    assert sample_scene(spec, 8) != a


def _solid_shapes(config: SceneConfig):
    recipes = furniture_recipes()
    shapes = []
    for i, f in enumerate(config.furniture):
        recipe = recipes[f.kind]
        if recipe.solid and not recipe.wall:
            shapes.append((f"furniture {i} {f.kind}",
                           footprint(f.x, f.y, yaw=f.yaw, depth=f.size[1], length=f.size[0])))
    for i, a in enumerate(config.agents):
        if a.posture == "standing":
            shapes.append((f"agent {i} {a.kind}", Point(a.x, a.y).buffer(AGENT_RADIUS[a.kind] * 0.99)))
    return shapes


@pytest.mark.parametrize("domain", DOMAINS)
def test_placement_never_overlaps_and_stays_in_the_room(domain):
    spec = get_spec(domain)
    for seed in SEEDS:
        config = sample_scene(spec, seed)
        shapes = _solid_shapes(config)
        room = config.room
        for name, shape in shapes:
            x0, y0, x1, y1 = shape.bounds
            assert x0 >= 0 and y0 >= 0 and x1 <= room.width and y1 <= room.depth, (seed, name)
        for i, (name_a, a) in enumerate(shapes):
            for name_b, b in shapes[i + 1 :]:
                assert a.intersection(b).area < 1e-6, f"{domain} seed {seed}: {name_a} overlaps {name_b}"


@pytest.mark.parametrize("domain", DOMAINS)
def test_seated_agents_sit_on_seats_and_groups_face_their_centre(domain):
    spec = get_spec(domain)
    recipes = furniture_recipes()
    for seed in SEEDS:
        config = sample_scene(spec, seed)
        for a in config.agents:
            if a.posture in ("sitting", "lying"):
                seat = config.furniture[a.seat]
                assert recipes[seat.kind].seats > 0
                assert footprint(seat.x, seat.y, yaw=seat.yaw, depth=seat.size[1],
                                 length=seat.size[0]).buffer(1e-3).contains(Point(a.x, a.y))
                assert a.seat_height == recipes[seat.kind].seat_height
            if a.group >= 0 and a.kind != "robot":
                g = config.groups[a.group]
                assert math.hypot(a.x - g.cx, a.y - g.cy) == pytest.approx(g.radius, abs=0.01)
                toward = math.degrees(math.atan2(g.cy - a.y, g.cx - a.x)) % 360
                assert abs((a.yaw - toward + 180) % 360 - 180) < 0.5


@pytest.mark.parametrize("domain", DOMAINS)
def test_robot_is_in_view(domain):
    spec = get_spec(domain)
    for seed in SEEDS:
        config = sample_scene(spec, seed)
        u, v, depth = project(config.camera, 256, height=144,
                              points=np.array([[config.robot.x, config.robot.y, 0.7]]))[0]
        assert depth > 0 and 0 <= u < 256 and 0 <= v < 144


def test_social_features_span_their_range_across_home_scenes():
    spec = get_spec("Home")
    feats = [scene_features(sample_scene(spec, scene_seed(0, "Home", i))) for i in range(150)]
    closest = np.array([f["Distance to closest human"] for f in feats])
    present = closest[closest < 50]
    assert present.min() < 1.0 and present.max() > 3.0 and (closest == 50).any()
    directions = np.array([f["Direction to closest human"] for f in feats])
    directions = directions[directions < 1000]
    assert np.histogram(directions, bins=4, range=(0, 360))[0].min() > 0
    for name in ("Robot within group?", "Robot facing group?", "Music playing?", "Robot facing closest human?",
                 "Closest human facing robot?"):
        values = {f[name] for f in feats}
        assert values == {0.0, 1.0}, name
    for name in ("Number of children", "Number of animals", "Number of people sitting/laying in sofa?"):
        assert max(f[name] for f in feats) >= 1 and min(f[name] for f in feats) == 0, name


@pytest.mark.parametrize("domain", DOMAINS)
def test_each_spec_renders_with_agent_ids(renderer, domain):
    config = sample_scene(get_spec(domain), 3)
    frame = renderer.render(config)
    assert frame.rgb.shape == (144, 256, 3) and frame.rgb.dtype == np.uint8
    assert frame.instances.shape == (144, 256) and frame.instances.dtype == np.int32
    assert frame.rgb.std() > 10  # not a blank image
    ids = set(np.unique(frame.instances)) - {0}
    assert ids <= set(frame.table) and set(frame.table) == set(range(1, len(config.agents) + 1))
    assert frame.table[1].kind == "robot" and frame.table[1].pixels > 0
    for k, info in frame.table.items():
        assert info.pixels == int((frame.instances == k).sum())


def test_same_config_renders_the_same_frame(renderer):
    config = sample_scene(get_spec("Home"), 11)
    first = renderer.render(config)
    renderer.render(sample_scene(get_spec("Hallway"), 1))  # something else in between
    second = renderer.render(config)
    assert np.array_equal(first.instances, second.instances)
    assert np.abs(first.rgb.astype(int) - second.rgb.astype(int)).mean() < 0.5


def test_each_agent_owns_its_pixels_and_a_hidden_agent_is_reported(renderer):
    # A person in the open in front of the robot, and a child behind a tall shelf seen from the camera.
    from edd_sim.scene.scene_config import Furniture

    shelf = Furniture("shelf", 4.0, 4.0, 0.0, (2.0, 0.4, 2.0), (0.6, 0.4, 0.2))
    config = scene(robot=agent("robot", 3.0, 2.0, 90.0),
                   others=(agent("adult", 5.5, 2.5, 180.0), agent("child", 4.6, 4.3, 0.0)),
                   furniture=(shelf,))
    config = config.replace(camera=type(config.camera)((0.5, 4.0, 1.6), (4.0, 4.0, 1.0), 60.0))
    frame = renderer.render(config)
    assert frame.table[3].kind == "child" and frame.table[3].pixels == 0
    assert frame.hidden == [2]
    for k in (1, 2):  # the robot and the adult are visible, and their pixels are theirs alone
        assert frame.table[k].pixels > 20
        ys, xs = np.nonzero(frame.instances == k)
        u, v, _ = project(config.camera, 256, height=144,
                          points=np.array([[config.agents[k - 1].x, config.agents[k - 1].y, 0.6]]))[0]
        assert xs.min() - 3 <= u <= xs.max() + 3 and ys.min() - 3 <= v <= ys.max() + 3


BAD_SPECS = [
    ({"domain": "home_1"}, "field 'domain'", "CamelCase"),
    ({"room": {"width": [8, 6]}}, "field 'room.width'", "min <= max"),
    ({"furniture": [{"kind": "throne", "count": [1, 1]}]}, "field 'furniture[0].kind'", "allowed:"),
    ({"furniture": [{"kind": "chair", "count": [1, 1], "place": "front", "target": "desk"}]}, "furniture[0].target", "earlier"),
    ({"population": {"adults": [0, 3], "group": {"prob": 2, "size": [3, 4], "radius": [0.5, 1]}}}, "population.group.prob", "[0, 1]"),
    ({"robot": {"model": "pepper", "placement": {"free": 0.5}, "distance": [0.5, 3]}}, "field 'robot.placement'", "sum to 1"),
    ({"norms": {"offsets": {"Dancing": 1.0}}}, "norms.offsets.Dancing", "unknown action"),
    ({"norms": {"terms": [{"action": "Cleaning", "feature": "mood", "coef": 1}]}}, "norms.terms[0].feature", "unknown feature"),
    ({"camera": {"height": [2, 3], "fovy": [50, 60], "pitch": [20, 30], "mount": "ceiling"}}, "field 'camera.mount'", "one of corner, end"),
    ({"colour": "red"}, "field 'colour'", "unknown field"),
]


@pytest.mark.parametrize("change, field, allowed", BAD_SPECS)
def test_bad_specs_name_the_file_the_field_and_what_is_allowed(tmp_path: Path, change, field, allowed):
    data = yaml.safe_load(Path(get_spec("Home").path).read_text())
    for key, value in change.items():
        data[key] = {**data[key], **value} if isinstance(value, dict) and isinstance(data.get(key), dict) else value
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(SpecError) as err:
        load_spec(path)
    message = str(err.value)
    assert str(path) in message and field in message and allowed in message


def test_invalid_yaml_and_missing_file(tmp_path: Path):
    bad = tmp_path / "broken.yaml"
    bad.write_text("domain: [Home\n")
    with pytest.raises(SpecError, match="broken.yaml: not valid YAML"):
        load_spec(bad)
    with pytest.raises(SpecError, match="cannot read"):
        load_spec(tmp_path / "absent.yaml")


def test_a_new_domain_is_one_yaml_file(tmp_path: Path, monkeypatch):
    data = yaml.safe_load(Path(get_spec("SmallOffice").path).read_text())
    data["domain"] = "TinyOffice"
    data["room"]["width"] = [3.0, 3.2]
    (tmp_path / "tiny-office.yaml").write_text(yaml.safe_dump(data))
    monkeypatch.setenv("EDD_SIM_SCENES", str(tmp_path))
    get_spec.cache_clear()
    try:
        assert "TinyOffice" in spec_files()
        config = sample_scene(get_spec("TinyOffice"), 0)
        assert config.domain == "TinyOffice" and 3.0 <= config.room.width <= 3.2
    finally:
        get_spec.cache_clear()


def test_render_cli_writes_images_masks_and_configs(tmp_path: Path):
    from typer.testing import CliRunner

    from edd_sim.cli import app

    result = CliRunner().invoke(app, ["render", "--domain", "Hallway", "--n", "2", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in (tmp_path / "rgb").iterdir()) == ["Hallway_0.png", "Hallway_1.png"]
    saved = json.loads((tmp_path / "scenes" / "Hallway_0.json").read_text())
    assert SceneConfig.from_dict(saved["config"]).domain == "Hallway"
    assert (tmp_path / "contact-sheet.png").exists()
    bad = CliRunner().invoke(app, ["render", "--domain", "Hallway", "--size", "big"])
    assert bad.exit_code == 2 and "expected WIDTHxHEIGHT" in bad.output


def _robot_placements(monkeypatch, reject_first: bool = False) -> list[dict]:
    """Record each draw of the people that ``sample_scene`` offers ``place_robot``: the people, their seed and
    whether the robot found a place (``reject_first``: the first draw is refused whatever it is)."""
    from edd_sim.scene import sampling

    calls: list[dict] = []
    place = sampling.place_robot

    def recording(spec, agents, *, groups, layout, camera, room, seed):
        robot = None if reject_first and not calls else place(spec, agents, groups=groups, layout=layout,
                                                              camera=camera, room=room, seed=seed)
        calls.append({"agents": tuple(agents), "seed": seed, "placed": robot is not None})
        return robot

    monkeypatch.setattr(sampling, "place_robot", recording)
    return calls


def test_a_crowd_that_leaves_the_robot_no_room_is_drawn_again(monkeypatch):
    """SmallOffice scene 125 of dataset seed 0: its first draw of people leaves no free place for the robot
    in view (make demo at 200 images per domain stopped there); the sampler draws the people again, with
    another seed, and the scene has the people of the draw that let the robot in."""
    from edd_sim.scene.sampling import retry_seed, sample_scene, scene_seed
    from edd_sim.scene.spec import get_spec

    spec = get_spec("SmallOffice")
    seed = scene_seed(0, "SmallOffice", 125)
    calls = _robot_placements(monkeypatch)
    config = sample_scene(spec, seed)
    assert config.seed == seed and config.agents[0].kind == "robot"
    assert len(calls) >= 2 and not calls[0]["placed"] and calls[-1]["placed"]  # the first draw was rejected
    assert [c["seed"] for c in calls] == [seed] + [retry_seed(seed, k) for k in range(1, len(calls))]
    assert calls[-1]["agents"] != calls[0]["agents"]  # a new crowd, not the rejected one again
    assert config.agents[1:] == calls[-1]["agents"]


def test_a_rejected_draw_of_people_is_replaced_by_another(monkeypatch):
    """Whatever the scene: when the robot finds no place, the next draw has other people, and the scene
    keeps the scene's own seed, room and furniture."""
    from edd_sim.scene.sampling import sample_scene, scene_seed
    from edd_sim.scene.spec import get_spec

    spec = get_spec("Home")
    seed = scene_seed(0, "Home", 0)
    plain = sample_scene(spec, seed)
    calls = _robot_placements(monkeypatch, reject_first=True)
    redrawn = sample_scene(spec, seed)
    assert len(calls) == 2 and calls[0]["agents"] == plain.agents[1:]
    assert redrawn.agents[1:] == calls[1]["agents"] != plain.agents[1:]
    assert (redrawn.seed, redrawn.room, redrawn.furniture, redrawn.camera) == (plain.seed, plain.room,
                                                                             plain.furniture, plain.camera)
