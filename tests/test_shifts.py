"""Rendered shifts, counterfactual pairs and ``edd-sim sequence``."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from edd_sim.labels.norm_model import norm_scores
from edd_sim.cli import app
from edd_sim.constants import ACTIONS
from edd_sim.probe.counterfactual import (CounterfactualError, Pair, environment_swap, layout_of, pairs,
                                          relative_poses, render_pairs, social_swap, standing_arrangement,
                                          true_change)
from edd_sim.labels.norm_model import expected_scores
from edd_sim.scene.scene_config import SceneConfig
from edd_sim.scene.sampling import AGENT_RADIUS, ROBOT_HEIGHT, ROBOT_RADII, in_view, sample_scene, scene_seed
from edd_sim.probe.shifts import (CONFIG_KINDS, KINDS, Shift, ShiftError, apply_shift, get_shift, list_shifts,
                            load_shifts, render_shifted, shift_config, shift_spec, shifted_scene)
from edd_sim.scene.spec import get_spec

SIZE = (128, 72)
DOMAINS = ("Home", "BigOffice-2", "Hallway", "MeetingRoom")
SEEDS = (0, 1)


def _cases():
    """(domain, seed, unshifted config) for a few scenes."""
    return [(d, s, sample_scene(get_spec(d), scene_seed(7, d, s))) for d in DOMAINS for s in SEEDS]


CASES = _cases()


def _diff(a, b, path=()) -> set[tuple]:
    """Paths of the leaf fields where two (nested) SceneConfig values differ."""
    if dataclasses.is_dataclass(a):
        return set().union(*(_diff(getattr(a, f.name), getattr(b, f.name), path + (f.name,))
                             for f in dataclasses.fields(a)))
    if isinstance(a, tuple) and a and dataclasses.is_dataclass(a[0]):
        if len(a) != len(b):
            return {path}
        return set().union(*(_diff(x, y, path + (i,)) for i, (x, y) in enumerate(zip(a, b))))
    return set() if a == b else {path}


def _max_severity(shift: Shift) -> int:
    return 5 if shift.has_severity else 1


# ---------------------------------------------------------------- the shifts file
def test_every_kind_is_declared_and_lists():
    shifts = list_shifts()
    assert {s.kind for s in shifts} == set(KINDS)
    assert {s.params["model"] for s in shifts if s.kind == "embodiment"} == {"nao", "pr2"}
    extra = {"Kitchen", "Cafe", "Classroom", "Library", "HospitalWard", "Lobby"}
    assert {s.params["domain"] for s in shifts if s.kind == "domain"} == extra
    result = CliRunner().invoke(app, ["shifts"])
    assert result.exit_code == 0 and "camera-low" in result.output and "embodiment" in result.output


ALLOWED = {  # what a config-level shift may change: predicates on diff paths
    "lighting": lambda p: p[0] == "lighting",
    "camera": lambda p: p[0] == "camera",
    "appearance": lambda p: p[0] == "agents" and p[1] >= 1 and p[2] in ("top", "bottom", "height"),
    "embodiment": lambda p: p[:2] == ("agents", 0) and p[2] in ("model", "height"),
    "palette": lambda p: p in {("room", "wall_color"), ("room", "floor_color"), ("room", "floor_material")}
    or (p[0] == "furniture" and p[2] == "color"),
}


@pytest.mark.parametrize("shift", [s for s in list_shifts() if s.kind in CONFIG_KINDS], ids=lambda s: s.name)
def test_config_shift_changes_what_it_says_and_nothing_else(shift: Shift):
    changed = set()
    for domain, _, base in CASES:
        shifted = apply_shift(get_spec(domain), base.seed, shift=shift, severity=_max_severity(shift))
        diff = _diff(base, shifted)
        assert all(ALLOWED[shift.kind](p) for p in diff), (shift.name, sorted(diff))
        changed |= diff
        if shift.kind == "appearance":  # only people change
            assert all(base.agents[p[1]].kind in ("adult", "child") for p in diff)
    assert changed, f"{shift.name} changed nothing"


def test_config_shifts_do_what_their_parameters_say():
    domain, _, base = CASES[0]
    dim = apply_shift(domain, base.seed, shift="dim", severity=5)
    assert np.allclose(dim.lighting.ambient, np.array(base.lighting.ambient) * 0.25, atol=1e-4)
    assert np.allclose(dim.lighting.lights[0].color, np.array(base.lighting.lights[0].color) * 0.25, atol=1e-4)
    warm = apply_shift(domain, base.seed, shift="warm-light", severity=5).lighting.ambient
    assert warm[0] > warm[1] > warm[2]  # a warm cast
    for model in ("nao", "pr2"):
        robot = apply_shift(domain, base.seed, shift=model, severity=1).robot
        assert robot.model == model and robot.height == ROBOT_HEIGHT[model]
        assert (robot.x, robot.y, robot.yaw) == (base.robot.x, base.robot.y, base.robot.yaw)
    wide = apply_shift(domain, base.seed, shift="camera-wide", severity=5).camera
    assert wide.fovy == pytest.approx(base.camera.fovy + 30) and wide.position == base.camera.position
    low = apply_shift(domain, base.seed, shift="camera-low", severity=5).camera
    assert low.position[2] == pytest.approx(base.camera.position[2] - 1.2)
    # looking the same way: the view direction is unchanged
    assert np.allclose(np.subtract(low.look_at, low.position), np.subtract(base.camera.look_at, base.camera.position),
                       atol=1e-3)
    heights = [apply_shift(domain, base.seed, shift="camera-pitch", severity=s).camera.look_at[2] for s in range(6)]
    assert heights == sorted(heights, reverse=True)  # more severity, steeper down
    ambient = [apply_shift(domain, base.seed, shift="dim", severity=s).lighting.ambient[0] for s in range(6)]
    assert ambient == sorted(ambient, reverse=True) and ambient[0] == base.lighting.ambient[0]


SPEC_FIELD = {"clutter": "furniture", "crowding": "population", "placement": "robot"}
KEEPS = {  # SceneConfig fields a spec-level shift leaves as they were (independent sampling stages)
    "clutter": ("room", "camera", "lighting", "work_radius"),
    "crowding": ("room", "camera", "furniture", "music", "lighting", "work_radius"),
    "placement": ("room", "camera", "furniture", "music", "lighting", "work_radius", "groups"),
}


@pytest.mark.parametrize("shift", [s for s in list_shifts() if s.kind in SPEC_FIELD], ids=lambda s: s.name)
def test_spec_shift_changes_what_it_says_and_nothing_else(shift: Shift):
    for domain in DOMAINS:
        spec = get_spec(domain)
        shifted = shift_spec(spec, shift, 5)
        changed = {f.name for f in dataclasses.fields(spec) if getattr(spec, f.name) != getattr(shifted, f.name)}
        assert changed <= {SPEC_FIELD[shift.kind]}
    changed_agents = False
    for domain, _, base in CASES:
        config = apply_shift(domain, base.seed, shift=shift, severity=5)
        if config.seed != base.seed:  # re-drawn: the shifted spec left no place for the robot
            continue
        for name in KEEPS[shift.kind]:
            assert getattr(config, name) == getattr(base, name), (shift.name, domain, name)
        if shift.kind == "placement":
            assert config.agents[1:] == base.agents[1:]
        changed_agents |= config.agents != base.agents
    assert changed_agents


def test_spec_shifts_do_what_their_parameters_say():
    home = get_spec("Home")
    crowd = shift_spec(home, "crowd", 5).population
    assert crowd.adults == (home.population.adults[0] + 6, home.population.adults[1] + 6)
    assert crowd.group.prob == pytest.approx(home.population.group.prob + 0.3)
    assert shift_spec(home, "crowd", 1).population.adults == (1, 6)  # 6 * 1/5 rounds to 1
    assert all(rule.count == (0, 0) for rule in shift_spec(home, "clutter-less", 5).furniture)
    more = shift_spec(home, "clutter-more", 5).furniture
    assert [r.count for r in more][:3] == [(3, 3), (3, 3), (3, 3)]  # 1 * 2.5 rounds half up
    placement = shift_spec(home, "robot-in-group", 5).robot.placement
    assert placement["in_group"] == pytest.approx(0.4) and placement["free"] == 0
    n_people = [sum(a.kind in ("adult", "child") for a in c.agents) for _, _, c in CASES]
    n_crowd = [sum(a.kind in ("adult", "child") for a in apply_shift(d, c.seed, shift="crowd",
                                                                     severity=5).agents) for d, _, c in CASES]
    assert sum(n_crowd) > sum(n_people)


def test_domain_shift_samples_and_labels_the_new_domain():
    config, spec = shifted_scene("Home", 3, shift="kitchen", severity=1)
    assert config.domain == spec.domain == "Kitchen" and config == sample_scene(get_spec("Kitchen"), 3)
    assert shifted_scene("Home", 3, shift="kitchen", severity=0)[0] == sample_scene(get_spec("Home"), 3)


@pytest.mark.parametrize("shift", list_shifts(), ids=lambda s: s.name)
def test_severity_zero_is_identity_and_same_seed_same_scene(shift: Shift):
    domain, _, base = CASES[1]
    spec = get_spec(domain)
    assert apply_shift(spec, base.seed, shift=shift, severity=0) == base
    assert shift_spec(spec, shift, 0) is spec and shift_config(base, shift, severity=0) is base
    top = _max_severity(shift)
    assert apply_shift(spec, base.seed, shift=shift,
                       severity=top) == apply_shift(spec, base.seed, shift=shift.name, severity=top)
    if shift.name == "camera-move":  # the seed picks the direction
        moves = {tuple(np.subtract(shift_config(base, shift, severity=top, seed=seed).camera.position,
                                   base.camera.position).round(3))
                 for seed in range(4)}
        assert len(moves) > 1


def test_bad_severity():
    with pytest.raises(ShiftError, match=r"severity 6 .* allowed: 0, 1, 2, 3, 4, 5"):
        apply_shift("Home", 0, shift="dim", severity=6)
    with pytest.raises(ShiftError, match=r"severity 3 .* allowed: 0, 1"):
        apply_shift("Home", 0, shift="nao", severity=3)
    with pytest.raises(ShiftError, match="unknown shift 'fog'"):
        get_shift("fog")


@pytest.mark.parametrize("entry,message", [
    ({"kind": "weather"}, r"field 'shifts.x.kind': expected one of lighting, camera"),
    ({"kind": "lighting", "fov": 3}, r"field 'shifts.x.fov': unknown field; allowed: .*brightness"),
    ({"kind": "lighting", "brightness": 100}, r"field 'shifts.x.brightness': expected a number in \[0.02, 20\]"),
    ({"kind": "lighting"}, r"field 'shifts.x': a lighting shift needs one of brightness"),
    ({"kind": "crowding", "adults": 1.5}, r"field 'shifts.x.adults': expected an integer"),
    ({"kind": "appearance", "clothes_palette": "tartan"}, r"field 'shifts.x.clothes_palette': unknown palette 'tartan'"),
    ({"kind": "embodiment", "model": "spot"}, r"field 'shifts.x.model': expected one of pepper, nao, pr2"),
    ({"kind": "domain", "domain": "Attic"}, r"field 'shifts.x.domain': expected one of .*Kitchen"),
    ({"kind": "placement", "placement": {"free": 0.5}}, r"field 'shifts.x.placement': probabilities must sum to 1"),
    ({"kind": "embodiment", "model": "nao", "severities": [3]}, r"field 'shifts.x.severities': .* from 1, got \[3\]"),
    ({"kind": "clutter", "kinds": ["sofa"]}, r"a clutter shift needs furniture"),
    ({"kind": "clutter", "furniture": 2, "kinds": ["throne"]}, r"field 'shifts.x.kinds': expected a list of furniture"),
])
def test_bad_shifts_file_names_file_field_and_allowed(tmp_path: Path, entry, message):
    path = tmp_path / "shifts.yaml"
    path.write_text(yaml.safe_dump({"shifts": {"x": entry}}))
    with pytest.raises(ShiftError, match=message) as info:
        load_shifts(path)
    assert str(path) in str(info.value)


def test_bad_shift_names_and_files(tmp_path: Path):
    path = tmp_path / "shifts.yaml"
    path.write_text(yaml.safe_dump({"shifts": {"Camera_Low": {"kind": "camera", "fovy": 3}}}))
    with pytest.raises(ShiftError, match="lower-case words joined by '-'"):
        load_shifts(path)
    path.write_text("shifts: [unclosed")
    with pytest.raises(ShiftError, match="not valid YAML"):
        load_shifts(path)
    path.write_text(yaml.safe_dump({"shift": {}}))
    with pytest.raises(ShiftError, match=r"field 'shift': unknown field; allowed: shifts"):
        load_shifts(path)


# ---------------------------------------------------------------- counterfactual pairs
def _standing_sources():
    return [c for _, _, c in CASES if len(standing_arrangement(c).agents) >= 2]


def _fits(config) -> bool:
    layout = layout_of(config)
    from shapely.geometry import Point

    for a in config.agents:
        if a.posture != "standing":  # seated people sit on (inside) their seat's footprint
            continue
        radius = ROBOT_RADII[a.model] if a.kind == "robot" else AGENT_RADIUS[a.kind]
        if not layout.fits(Point(a.x, a.y).buffer(radius - 1e-6, quad_segs=6)):
            return False
    return True


def test_environment_swap_keeps_the_arrangement_exactly():
    sources = _standing_sources()
    assert len(sources) >= 3
    swapped = 0
    for i, a in enumerate(sources):
        target = "Kitchen" if a.domain != "Kitchen" else "Home"
        try:
            b = environment_swap(a, target, 100 + i)
        except CounterfactualError as e:  # a corridor-long arrangement may fit no kitchen; pairs() trims those
            assert "no collision-free place in view for the arrangement" in str(e)
            continue
        swapped += 1
        a0 = standing_arrangement(a)
        assert b.domain == target and len(b.agents) == len(a0.agents)
        assert np.allclose(relative_poses(a0), relative_poses(b), atol=1e-9)  # yaw too (both in [0, 360))
        for x, y in zip(a0.agents, b.agents):  # only the pose moves
            assert dataclasses.replace(x, x=0, y=0, yaw=0) == dataclasses.replace(y, x=0, y=0, yaw=0)
        for ga, gb in zip(a0.groups, b.groups):
            ca = (ga.cx - a0.robot.x, ga.cy - a0.robot.y)
            cb = (gb.cx - b.robot.x, gb.cy - b.robot.y)
            assert math.hypot(*ca) == pytest.approx(math.hypot(*cb)) and ga.radius == gb.radius
        assert (b.music, b.work_radius) == (a.music, a.work_radius)
        spec = get_spec(target)
        assert spec.room.width[0] <= b.room.width <= spec.room.width[1]
        assert _fits(b) and in_view(b.camera, b.robot.x, y=b.robot.y, z=b.robot.height / 2)
        assert b == environment_swap(a, target, 100 + i)  # seeded
    assert swapped >= 3, f"only {swapped} of {len(sources)} arrangements could be swapped"  # 4 of 5 here


def test_social_swap_keeps_the_room_exactly():
    for _, _, a in CASES:
        b = social_swap(a, a.seed + 1)
        for name in ("domain", "room", "furniture", "camera", "lighting", "music"):
            assert getattr(b, name) == getattr(a, name)
        assert b.agents != a.agents and _fits(b)
        assert social_swap(a, a.seed) == a  # the source's own seed redraws the source's arrangement


def test_pairs_and_true_change():
    found = pairs(["Home", "MeetingRoom"], 3, seed=4)
    assert [(p.kind, p.index) for p in found] == [(k, i) for i in range(3) for k in ("environment", "social")]
    assert found == pairs(["Home", "MeetingRoom"], 3, seed=4)
    for p in found:
        want = norm_scores(p.b, get_spec(p.b.domain)) - norm_scores(p.a, get_spec(p.a.domain))
        assert np.allclose([p.true_change[a] for a in ACTIONS], want, atol=1e-5)
        assert np.allclose(true_change(p.a, p.b), want)
        assert Pair.from_dict(json.loads(json.dumps(p.to_dict()))) == p
        if p.kind == "environment":
            assert p.a.domain != p.b.domain
            assert np.allclose(relative_poses(p.a), relative_poses(p.b), atol=1e-9)
        else:
            assert (p.a.room, p.a.furniture, p.a.camera, p.a.lighting) == (p.b.room, p.b.furniture, p.b.camera,
                                                                          p.b.lighting)
    with pytest.raises(ValueError, match="kinds from environment, social"):
        pairs(["Home"], 1, seed=0, kinds=("weather",))


# ---------------------------------------------------------------- rendering (one renderer per process)
def test_render_shifted_writes_the_dataset_layout(tmp_path: Path):
    from edd_sim.data.dataset import load_dataset
    from edd_sim.data.generate import generate

    base = generate(["Home"], 1, seed=3, out=tmp_path / "base", width=SIZE[0], height=SIZE[1], progress=False)
    collection = render_shifted(["Home"], "crowd", severity=4, n=1, seed=3, out=tmp_path / "crowd", width=SIZE[0],
                                height=SIZE[1], progress=False)
    table = load_dataset(tmp_path / "crowd")
    assert list(table["image_id"]) == ["Pepper_Home_0"]
    sidecar = json.loads((collection / "Pepper" / "Scenes" / "Home_0.json").read_text())
    seed = scene_seed(3, "Home", 0)
    config, spec = shifted_scene("Home", seed, shift="crowd", severity=4)
    assert SceneConfig.from_dict(sidecar["config"]) == config
    assert sidecar["norm_scores"] == dict(zip(ACTIONS, np.round(expected_scores(config, spec), 6).tolist()))
    assert np.allclose([sidecar["expected"][a] for a in ACTIONS], norm_scores(config, spec), atol=1e-6)
    assert json.loads((collection / "shift.json").read_text())["severity"] == 4
    plain = json.loads((base / "Pepper" / "Scenes" / "Home_0.json").read_text())
    assert plain["config"]["room"] == sidecar["config"]["room"]  # the same scene, shifted
    with pytest.raises(ValueError, match="holds shift 'crowd' at severity 4"):
        render_shifted(["Home"], "dim", severity=2, n=1, seed=3, out=tmp_path / "crowd", width=SIZE[0], height=SIZE[1],
                       progress=False)
    with pytest.raises(ValueError, match="holds an unshifted dataset"):
        render_shifted(["Home"], "dim", severity=2, n=1, seed=3, out=tmp_path / "base", width=SIZE[0], height=SIZE[1],
                       progress=False)
    kitchen = render_shifted(["Home", "Hallway"], "kitchen", severity=1, n=1, seed=3, out=tmp_path / "kitchen",
                             width=SIZE[0], height=SIZE[1], progress=False)
    assert sorted(p.name for p in (kitchen / "Pepper" / "Images").iterdir()) == ["Kitchen_0.png"]


def test_render_pairs(tmp_path: Path):
    from edd_sim.data.dataset import load_dataset

    found = pairs(["Home", "Hallway"], 1, seed=2)
    out = render_pairs(found, tmp_path / "pairs", width=SIZE[0], height=SIZE[1], progress=False)
    records = json.loads((out / "pairs.json").read_text())["pairs"]
    assert len(records) == 2
    for record, p in zip(records, found):
        for side in ("a", "b"):
            table = load_dataset(out / record[f"root_{side}"])
            row = table.set_index("image_id").loc[record[f"image_{side}"]]
            sidecar = json.loads(Path(row["scene_path"]).read_text())
            assert SceneConfig.from_dict(sidecar["config"]) == getattr(p, side)


def test_sequence_command_end_to_end(tmp_path: Path):
    from edd_sim.data.dataset import load_dataset
    from edd_sim.data.sequence import choose_domains, read_sequence

    out = tmp_path / "seq"
    runner = CliRunner()
    result = runner.invoke(app, ["sequence", "--domains", "Lobby,Home", "--per-domain", "1", "--seed", "3",
                                 "--out", str(out), "--size", f"{SIZE[0]}x{SIZE[1]}"])
    assert result.exit_code == 0, result.output
    assert read_sequence(out / "sequence.yaml") == ("Lobby", "Home")
    assert yaml.safe_load((out / "sequence.yaml").read_text()) == {"orders": {"sequence": ["Lobby", "Home"]}}
    assert sorted(load_dataset(out)["domain"]) == ["Home", "Lobby"]
    assert f"edd-sim train {out} --out runs/seq --domains Lobby,Home" in result.output

    sampled = choose_domains(sample=4, seed=9)
    assert len(set(sampled)) == 4 and sampled == choose_domains(sample=4, seed=9)
    for args, message in ((["--domains", "Home", "--sample", "2"], "either domains"),
                          (["--sample", "99"], "--sample must be 1-12"),
                          (["--domains", "Home,Attic"], "unknown domain 'Attic'"),
                          (["--domains", "Home,Home"], "given twice")):
        result = runner.invoke(app, ["sequence", "--out", str(tmp_path / "bad"), *args])
        assert result.exit_code == 2 and message in result.output, (args, result.output)


def test_a_style_shift_draws_the_same_scenes_and_labels_another_way(tmp_path):
    """``flat-look`` (kind style): the probe's shifted set holds the unshifted set's scenes, masks and labels;
    only the pixels differ, so a score difference between them is the look's alone."""
    from edd_sim.probe.shifts import render_shifted

    sets = {s: render_shifted(["Home"], "flat-look", severity=s, n=2, seed=5, out=tmp_path / f"s{s}", width=64,
                              height=36,
                              progress=False) for s in (0, 1)}
    base, flat = (sets[s] / "Pepper" for s in (0, 1))
    for name in ("Home_0", "Home_1"):
        assert (flat / "Scenes" / f"{name}.json").read_bytes() == (base / "Scenes" / f"{name}.json").read_bytes()
        assert (flat / "Masks" / f"{name}.png").read_bytes() == (base / "Masks" / f"{name}.png").read_bytes()
        assert (flat / "Images" / f"{name}.png").read_bytes() != (base / "Images" / f"{name}.png").read_bytes()
    manifests = [json.loads((sets[s] / "manifest.json").read_text()) for s in (0, 1)]
    assert [m["style"] for m in manifests] == ["textured", "flat"]
