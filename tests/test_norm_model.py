"""Norm model (shipped home ridge model), domain modifiers and simulated raters."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from edd_sim.constants import ACTIONS, MANNERSDB_FEATURES
from edd_sim.labels.features import scene_features, scene_terms
from edd_sim.labels.norm_model import (MANNERSDB_ACTIONS, NormModelError, apply_modifiers, default_model, encode,
                                expected_scores, label_table, norms_dir, predict_raw)
from edd_sim.labels.raters import default_model as rater_model
from edd_sim.labels.raters import label, rate
from edd_sim.scene.scene_config import Group
from edd_sim.scene.spec import Norms, NormTerm
from scene_builders import agent, ring, scene

MODEL = json.loads((norms_dir() / "home-ridge-reencoded.json").read_text())
RANGES = {f["name"]: f for f in json.loads((norms_dir() / "home-ridge-normalised.json").read_text())["features"]}
VAC, CONV = ACTIONS.index("Vaccum Cleaning"), ACTIONS.index("Starting a conversation")


def by_hand(encoded: dict[str, float], work_radius: float) -> np.ndarray:
    """Intercept + sum(coef x encoded) straight from the JSON; circle models, arrow for conversation."""
    out = []
    for action in ACTIONS:
        scene_type = "arrow" if action == "Starting a conversation" else "circle"
        fitted = MODEL["actions_by_scene_type"][scene_type][MANNERSDB_ACTIONS[action]]
        x = dict(encoded, **{"Robot work radius": 0.0 if scene_type == "arrow" else work_radius})
        out.append(fitted["intercept"] + sum(c * x[f] for f, c in fitted["coef"].items()))
    return np.clip(out, 1, 5)


def sentinel_encoding() -> dict[str, float]:
    """Every agent absent: present flags 0, distances 1.0, sin/cos 0, counts and flags 0."""
    return {f: (1.0 if f.endswith("|m/7") else 0.0) for f in MODEL["encoded_features"]}


def test_nobody_equals_intercept_plus_sentinel_terms():
    radius = 1.5
    expected = by_hand(sentinel_encoding(), radius / RANGES["Robot work radius"]["max"])
    got = predict_raw(scene_features(scene(work_radius=radius)))
    assert got.shape == (1, 9)
    np.testing.assert_allclose(got[0], expected, atol=1e-9)


def test_person_two_metres_ahead_by_hand():
    radius = 2.0
    enc = sentinel_encoding()
    enc.update({
        "Number of people": 1 / 9, "Number of agents in scene": (2 - 1) / (11 - 1),
        "Distance to closest human|present": 1.0, "Distance to closest human|m/7": 2 / 7,
        "Direction to closest human|present": 1.0, "Direction to closest human|cos": 1.0,
        "Direction from closest human to robot|present": 1.0, "Direction from closest human to robot|cos": 1.0,
        "Robot facing closest human?": 1.0, "Closest human facing robot?": 1.0,
    })
    raw = scene_features(scene(others=(agent("adult", 7.0, 4.0, 180.0),), work_radius=radius))
    assert encode(raw) == pytest.approx(dict(enc, **{"Robot work radius": radius / 2.998417}), abs=1e-9)
    np.testing.assert_allclose(predict_raw(raw)[0], by_hand(enc, radius / 2.998417), atol=1e-6)


def test_encoding_of_direction_and_capped_counts():
    raw = scene_features(scene(others=(agent("adult", 5.0, 2.0), agent("dog", 6, 4), agent("cat", 4, 4))))
    enc = encode(raw)
    assert enc["Direction to closest human|sin"] == pytest.approx(1.0)  # 90 degrees: on the right
    assert enc["Direction to closest human|cos"] == pytest.approx(0.0, abs=1e-12)
    assert raw["Number of animals"] == 2 and enc["Number of animals"] == 1.0  # capped at the fitted maximum
    assert encode(raw, extrapolate=True)["Number of animals"] == 2.0
    far = scene_features(scene(others=(agent("adult", 19.0, 4.0),), width=20))
    assert encode(far)["Distance to closest human|m/7"] == 1.0 and encode(far)["Distance to closest human|present"] == 1


def test_table_input_matches_dicts_and_names_missing_columns():
    configs = [scene(), scene(others=(agent("adult", 6, 4, 180),), music=True)]
    table = pd.DataFrame([scene_features(c) for c in configs], index=["a", "b"])
    np.testing.assert_allclose(predict_raw(table), np.vstack([predict_raw(scene_features(c)) for c in configs]))
    labels = label_table(table)
    assert list(labels.columns) == list(ACTIONS) and list(labels.index) == ["a", "b"]
    # Without the scene-type columns it still works; without a model input it says which.
    predict_raw(table.drop(columns=["Using circle", "Using arrow"]))
    with pytest.raises(NormModelError, match="missing MannersDB feature columns") as err:
        label_table(table.drop(columns=["Music playing?", "Number of children"]))
    assert "'Music playing?'" in str(err.value) and "'Number of children'" in str(err.value)
    with pytest.raises(NormModelError, match="missing values: 'Group radius'"):
        predict_raw(table.assign(**{"Group radius": [np.nan, 1.0]}))


def test_table_in_mannersdb_normalised_form():
    configs = [scene(), scene(others=ring(7.0, 4.0, 0.8, 3) + (agent("child", 4, 4, 0),), groups=(Group(7, 4, .8),))]
    raw = pd.DataFrame([scene_features(c) for c in configs])
    normalised = raw.copy()
    for name in MANNERSDB_FEATURES[2:]:
        lo, hi = RANGES[name]["min"], RANGES[name]["max"]
        normalised[name] = (raw[name] - lo) / (hi - lo)
    np.testing.assert_allclose(label_table(normalised, normalised=True).to_numpy(), predict_raw(raw), atol=1e-9)


def test_predictions_stay_on_the_scale():
    crowd = tuple(agent("adult", 1 + 0.7 * i, 1 + 0.5 * (i % 5), 30 * i) for i in range(12))
    for config in (scene(others=crowd, width=12), scene(others=crowd, width=12, music=True)):
        for extrapolate in (False, True):
            s = predict_raw(scene_features(config), extrapolate)
            assert ((s >= 1) & (s <= 5)).all()


# ---------------------------------------------------------------- the README's effects, qualitatively
def scores(config):
    return predict_raw(scene_features(config))[0]


def test_a_near_person_lowers_the_cleaning_actions():
    nobody, near, far = scene(), scene(others=(agent("adult", 6, 4, 180),)), scene(others=(agent("adult", 9, 4, 180),))
    for action in ("Vaccum Cleaning", "Mopping the Floor", "Carry Large Objects", "Cleaning"):
        i = ACTIONS.index(action)
        assert scores(near)[i] < scores(far)[i] < scores(nobody)[i], action


def test_a_near_animal_lowers_vacuuming():
    assert scores(scene(others=(agent("dog", 5.8, 4),)))[VAC] < scores(scene(others=(agent("dog", 9, 4),)))[VAC]


def test_a_group_the_robot_faces_raises_starting_a_conversation():
    group = dict(others=ring(7.5, 4.0, 0.8, 3), groups=(Group(7.5, 4.0, 0.8),))
    towards = scores(scene(**group))
    away = scores(scene(robot=agent("robot", 5, 4, 180.0), **group))
    assert towards[CONV] > away[CONV] + 0.5
    assert towards[CONV] > scores(scene())[CONV]


def test_music_lowers_vacuuming_and_conversation():
    for others in ((), (agent("adult", 7, 4, 180),)):
        quiet, loud = scores(scene(others=others)), scores(scene(others=others, music=True))
        assert loud[VAC] < quiet[VAC] and loud[CONV] < quiet[CONV]


# ---------------------------------------------------------------- domain modifiers
def test_modifiers_change_only_declared_actions():
    config = scene(others=(agent("adult", 6.0, 4.0, 180.0),))
    norms = Norms(offsets={"Starting a conversation": -1.0},
                  terms=(NormTerm("Vaccum Cleaning", "people near robot", -0.5),
                         NormTerm("Cleaning", "Distance to closest human", 0.25),
                         NormTerm("Cleaning", "Music playing?", -2.0)))
    base = expected_scores(config)
    shifted = expected_scores(config, norms)
    changed = {ACTIONS[i] for i in np.flatnonzero(~np.isclose(base, shifted))}
    assert changed == {"Starting a conversation", "Vaccum Cleaning", "Cleaning"}
    assert shifted[CONV] == pytest.approx(max(base[CONV] - 1.0, 1.0))
    assert shifted[VAC] == pytest.approx(max(base[VAC] - 0.5, 1.0))  # one person within 1.5 m
    assert shifted[ACTIONS.index("Cleaning")] == pytest.approx(min(base[ACTIONS.index("Cleaning")] + 0.25, 5.0))


def test_modifiers_clip_and_skip_absent_agents():
    raw, terms = scene_features(scene()), scene_terms(scene())
    base = predict_raw(raw)[0]
    norms = Norms(offsets={"Carry Drinks": 9.0}, terms=(NormTerm("Mopping the Floor", "Distance to closest human", 1.0),))
    out = apply_modifiers(base, raw, terms_values=terms, norms=norms)
    assert out[ACTIONS.index("Carry Drinks")] == 5.0  # clipped
    assert out[ACTIONS.index("Mopping the Floor")] == base[ACTIONS.index("Mopping the Floor")]  # 50 = absent
    assert (apply_modifiers(base, raw, terms_values=terms, norms=None) == base).all()
    with pytest.raises(NormModelError, match="'meeting'"):
        apply_modifiers(base, raw, terms_values={}, norms=Norms(terms=(NormTerm("Cleaning", "meeting", 1.0),)))


# ---------------------------------------------------------------- raters
def test_ratings_are_integers_on_the_scale_and_label_is_their_mean():
    rng = np.random.default_rng(0)
    for expected in (np.full(9, 1.0), np.full(9, 5.0), np.linspace(1, 5, 9)):
        r = rate(expected, rng)
        assert r.shape == (3, 9) and r.dtype.kind == "i" and r.min() >= 1 and r.max() <= 5
        np.testing.assert_allclose(label(r), r.mean(axis=0))
    assert label(np.array([[1, 2, 3, 4, 5, 1, 2, 3, 4], [2, 2, 3, 4, 5, 1, 2, 3, 5]]))[0] == 1.5


def test_same_generator_seed_same_ratings():
    expected = expected_scores(scene(others=(agent("adult", 7, 4, 180),)))
    a = rate(expected, np.random.default_rng(7), n_raters=5)
    b = rate(expected, np.random.default_rng(7), n_raters=5)
    assert a.shape == (5, 9) and (a == b).all()
    assert any((rate(expected, np.random.default_rng(s)) != a[:3]).any() for s in range(8, 12))


def test_rater_spread_matches_mannersdb():
    rng = np.random.default_rng(1)
    r = rate(np.full(9, 3.0), rng, n_raters=4000)
    sd = r.std(axis=0)
    target = default_model().rater_sd  # MannersDB's within-scene SD, in ACTIONS order
    assert np.abs(r.mean(axis=0) - rater_model().expected(np.full(9, 3.0))).max() < 0.08
    # Mid-scale is where ordinal raters disagree most: above MannersDB's average scene, not far above
    # (the pooled figures on sampled Home scenes are tests/test_raters.py's).
    assert ((sd > target - 0.05) & (sd < target + 0.25)).all()
    # The shared leniency correlates a rater's answers across actions: about var(leniency) / var(latent)
    # (a little less once cut into five answers).
    corr = np.corrcoef(r.T)[np.triu_indices(9, 1)].mean()
    model = rater_model()
    assert corr == pytest.approx(model.leniency_sd**2 / np.mean(model.sigma**2), abs=0.06)
    assert math.isclose(model.leniency_sd, 0.5)
