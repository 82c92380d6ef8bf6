"""Agent models: looks drawn from the seed and agent index, postures, per-agent masks, labels unchanged."""

import json
from pathlib import Path

import numpy as np
import pytest

from edd_sim.scene.assets import agent_parts
from edd_sim.scene.figures import OUTFITS, agent_look, draw_look, person, pet
from edd_sim.data.scene_jobs import Job, annotate, scene_files
from edd_sim.scene.sampling import sample_scene, scene_seed
from edd_sim.scene.scene_config import Agent, SceneConfig
from edd_sim.scene.spec import get_spec


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("EDD_SIM_CACHE", str(tmp_path / "cache"))


def _points(pieces) -> np.ndarray:
    return np.concatenate([m.vertices[np.unique(m.faces)] for ms in pieces.values() for m in ms])


def test_looks_come_from_the_seed_and_index_only():
    config = sample_scene(get_spec("Home"), scene_seed(0, "Home", 3))
    again = SceneConfig.from_json(config.to_json())
    looks = [agent_look(config, i) for i in range(len(config.agents))]
    assert looks == [agent_look(again, i) for i in range(len(again.agents))]
    other = config.replace(seed=config.seed + 1)
    people = [i for i, a in enumerate(config.agents) if a.kind in ("adult", "child")]
    assert any(agent_look(other, i) != looks[i] for i in people)  # another seed, other clothes


def test_the_same_scene_config_gives_the_same_labels_whatever_the_agents_look_like(tmp_path):
    """Features, expected scores and ratings read the SceneConfig only: rendering (and the looks drawn
    for it) changes none of them, and the sidecar holds exactly what annotate() gives."""
    domain, index, seed = "Home", 1, 7
    job = Job(domain=domain, index=index, seed=seed, folder=str(tmp_path), width=64, height=36, robot="Pepper")
    first, second = scene_files(job), scene_files(job)
    assert first == second  # same pixels, masks and labels
    sidecar = json.loads(first["scene"])
    config = SceneConfig.from_dict(sidecar["config"])
    labels = annotate(config, get_spec(domain), seed=scene_seed(seed, domain, index))
    for key in ("features", "scene_terms", "expected", "ratings"):
        assert sidecar[key] == json.loads(json.dumps(labels[key])), key
    assert config == sample_scene(get_spec(domain), scene_seed(seed, domain, index))


def test_each_agent_is_one_instance_id():
    from edd_sim.scene.render import Renderer

    config = sample_scene(get_spec("Home"), scene_seed(0, "Home", 0))
    frame = Renderer(128, 72).render(config)
    assert set(np.unique(frame.instances)) <= set(range(len(config.agents) + 1))
    assert sum(info.pixels > 0 for info in frame.table.values()) >= 2


def test_postures_sit_on_the_seat_stand_on_the_floor_and_lie_along_the_sofa():
    adult = Agent("adult", 0, 0, 0, 1.0)
    standing = _points(person(1.0, "standing", seat_height=0.0, child=False, look=draw_look(adult, 0, 0)))
    assert abs(standing[:, 2].min()) < 0.01 and abs(standing[:, 2].max() - 1.0) < 0.03
    seat = 0.26
    sitting = person(1.0, "sitting", seat_height=seat, child=False,
                     look=draw_look(Agent("adult", 0, 0, 0, 1.0, posture="sitting"), 0, 0))
    hips = _points({"bottom": sitting["bottom"]})
    assert hips[:, 2].max() < 0.82 and _points(sitting)[:, 2].max() < 0.9  # shorter than standing
    assert abs(hips[np.abs(hips[:, 0]) < 0.05][:, 2].min() - seat) < 0.03  # sits on the seat surface
    lying = _points(person(1.0, "lying", seat_height=seat, child=False,
                           look=draw_look(Agent("adult", 0, 0, 0, 1.0, posture="lying"), 0, 0)))
    extent = lying.max(0) - lying.min(0)
    assert extent[1] > 0.9 and extent[2] < 0.35 and lying[:, 2].min() >= seat - 0.01


def test_children_have_bigger_heads_for_their_height():
    child = Agent("child", 0, 0, 0, 1.0)
    grown = Agent("adult", 0, 0, 0, 1.0)
    c = person(1.0, "standing", seat_height=0.0, child=True, look=draw_look(child, 0, 0))
    a = person(1.0, "standing", seat_height=0.0, child=False, look=draw_look(grown, 0, 0))
    head = lambda p: np.ptp(_points({"skin": [m for m in p["skin"] if m.vertices[:, 2].min() > 0.7]})[:, 2])  # noqa: E731
    assert head(c) > head(a)


def test_models_stay_modest_and_use_their_colour_roles():
    for outfit_index in range(len(OUTFITS["adult"])):
        look = draw_look(Agent("adult", 0, 0, 0, 1.7), 0, 0)
        hair, pattern, sleeves, legwear = OUTFITS["adult"][outfit_index]
        look = look.__class__(**{**look.__dict__, "hair": hair, "pattern": pattern, "sleeves": sleeves,
                                 "legwear": legwear})
        pieces = person(1.0, "standing", seat_height=0.0, child=False, look=look)
        assert sum(len(m.faces) for ms in pieces.values() for m in ms) < 5000
        if pattern in ("stripes", "checks"):
            assert "top2" in pieces
    for kind in ("dog", "cat"):
        pieces = pet(1.0, kind == "cat", draw_look(Agent(kind, 0, 0, 0, 0.5), 0, 0))
        assert {"fur", "eye"} <= set(pieces)
    parts = agent_parts(Agent("adult", 0, 0, 0, 1.72), draw_look(Agent("adult", 0, 0, 0, 1.72), 3, 2))
    assert all(p.scale == pytest.approx(1.72) for p in parts) and all(Path(p.mesh).exists() for p in parts)
