"""MannersDB features and scene terms on hand-built scenes (robot at (5, 4) facing +x by default)."""

from __future__ import annotations

import pytest

from edd_sim.constants import MANNERSDB_FEATURES
from edd_sim.labels.features import facing, scene_features, scene_terms
from edd_sim.scene.scene_config import Group
from scene_builders import agent, facing_point, ring, scene, table

approx = pytest.approx

SENTINELS = {
    "Number of people in group": 0.0, "Group radius": 50.0, "Distance to group": 50.0,
    "Robot within group?": 0.0, "Robot facing group?": 0.0,
    "Distance to closest human": 50.0, "Distance to 2nd closest human": 50.0, "Distance to 3rd closest human": 50.0,
    "Direction to closest human": 1000.0, "Direction to 2nd closest human": 1000.0,
    "Direction to 3rd closest human": 1000.0, "Direction from closest human to robot": 1000.0,
    "Robot facing closest human?": 0.0, "Robot facing 2nd closest human?": 0.0, "Robot facing 3rd closest human?": 0.0,
    "Closest human facing robot?": 0.0, "2nd closest human facing robot?": 0.0, "3d closest human facing robot?": 0.0,
    "Number of children": 0.0, "Distance to closest child": 50.0, "Number of animals": 0.0,
    "Distance to closest animal": 50.0, "Number of people sitting/laying in sofa?": 0.0,
}


def test_all_columns_in_csv_order():
    assert tuple(scene_features(scene())) == MANNERSDB_FEATURES


def test_nobody_gives_sentinels():
    f = scene_features(scene(work_radius=1.5))
    assert {k: f[k] for k in SENTINELS} == SENTINELS
    assert f["Number of people"] == 0 and f["Number of agents in scene"] == 1
    assert f["Using circle"] == 1 and f["Using arrow"] == 0
    assert f["Robot work radius"] == 1.5 and f["Music playing?"] == 0


def test_person_two_metres_ahead_facing_the_robot():
    f = scene_features(scene(others=(agent("adult", 7.0, 4.0, 180.0),)))
    assert f["Distance to closest human"] == approx(2.0)
    assert f["Direction to closest human"] == approx(0.0, abs=1e-9)
    assert f["Direction from closest human to robot"] == approx(0.0, abs=1e-9)
    assert f["Robot facing closest human?"] == 1 and f["Closest human facing robot?"] == 1
    assert f["Number of people"] == 1 and f["Number of agents in scene"] == 2
    # Everyone else is absent.
    for k in ("Distance to 2nd closest human", "Direction to 2nd closest human", "Robot facing 2nd closest human?",
              "2nd closest human facing robot?", "Group radius", "Distance to group", "Distance to closest child",
              "Distance to closest animal"):
        assert f[k] == SENTINELS[k], k


def test_person_facing_away_from_the_robot():
    f = scene_features(scene(others=(agent("adult", 7.0, 4.0, 0.0),)))
    assert f["Direction from closest human to robot"] == approx(180.0)
    assert f["Closest human facing robot?"] == 0 and f["Robot facing closest human?"] == 1


@pytest.mark.parametrize("robot_yaw, person_xy", [(0.0, (5.0, 2.0)), (90.0, (6.0, 4.0)), (-135.0, (4.0, 5.0))])
def test_person_on_the_robot_right_is_direction_90(robot_yaw, person_xy):
    f = scene_features(scene(robot=agent("robot", 5.0, 4.0, robot_yaw), others=(agent("adult", *person_xy),)))
    assert f["Direction to closest human"] == approx(90.0)
    assert f["Robot facing closest human?"] == 0


def test_person_on_the_left_is_direction_270():
    f = scene_features(scene(others=(agent("adult", 5.0, 6.0),)))
    assert f["Direction to closest human"] == approx(270.0)


def test_facing_window_is_asymmetric():
    assert facing(44.0) == 1 and facing(46.0) == 0  # right side: up to 45
    assert facing(321.0) == 1 and facing(318.0) == 0  # left side: only 40
    assert facing(1000.0) == 0


def test_group_of_three_around_the_robot():
    f = scene_features(scene(others=ring(5.0, 4.0, 0.8, 3), groups=(Group(5.0, 4.0, 0.8),)))
    assert f["Number of people in group"] == 3 and f["Group radius"] == approx(0.8)
    assert f["Robot within group?"] == 1 and f["Distance to group"] == 0 and f["Robot facing group?"] == 1
    for k in ("closest", "2nd closest", "3rd closest"):
        assert f[f"Distance to {k} human"] == approx(0.8)
    # Members face the centre, where the robot stands.
    assert f["Closest human facing robot?"] == 1 and f["2nd closest human facing robot?"] == 1
    assert f["3d closest human facing robot?"] == 1
    assert f["Number of people"] == 3 and f["Number of agents in scene"] == 4


@pytest.mark.parametrize("robot_yaw, facing_group", [(0.0, 1.0), (180.0, 0.0), (90.0, 0.0)])
def test_group_in_front_of_or_behind_the_robot(robot_yaw, facing_group):
    config = scene(robot=agent("robot", 5.0, 4.0, robot_yaw), others=ring(8.0, 4.0, 0.7, 4),
                   groups=(Group(8.0, 4.0, 0.7),))
    f = scene_features(config)
    assert f["Distance to group"] == approx(3.0) and f["Robot within group?"] == 0
    assert f["Number of people in group"] == 4 and f["Group radius"] == approx(0.7)
    assert f["Robot facing group?"] == facing_group


def test_robot_member_of_one_group_picks_that_group():
    groups = (Group(7.0, 4.0, 0.6), Group(5.5, 4.0, 0.9))
    rim = ring(5.5, 4.0, 0.9, 4, group=1, start=0.0)  # at 0, 90, 180, 270 degrees
    others = ring(7.0, 4.0, 0.6, 5, group=0) + (rim[0], rim[1], rim[3])
    robot = agent("robot", 4.6, 4.0, 0.0, group=1)  # takes the free place on group 1's rim
    f = scene_features(scene(robot=robot, others=others, groups=groups))
    assert f["Number of people in group"] == 3 and f["Group radius"] == approx(0.9)
    assert f["Robot within group?"] == 1 and f["Distance to group"] == 0


def test_closest_group_when_robot_is_in_none():
    groups = (Group(1.5, 4.0, 0.6), Group(8.0, 4.0, 0.8))
    others = ring(1.5, 4.0, 0.6, 3, group=0) + ring(8.0, 4.0, 0.8, 5, group=1)
    f = scene_features(scene(others=others, groups=groups))
    assert f["Number of people in group"] == 5 and f["Distance to group"] == approx(3.0)


def test_dog_cat_and_child():
    others = (agent("dog", 6.0, 4.0), agent("cat", 5.0, 7.0), agent("child", 5.0, 6.0, -90.0))
    f = scene_features(scene(others=others))
    assert f["Number of animals"] == 2 and f["Distance to closest animal"] == approx(1.0)
    assert f["Number of children"] == 1 and f["Distance to closest child"] == approx(2.0)
    # The child is the only human; animals are not humans but are agents.
    assert f["Number of people"] == 1 and f["Distance to closest human"] == approx(2.0)
    assert f["Distance to 2nd closest human"] == 50 and f["Number of agents in scene"] == 4
    assert f["Closest human facing robot?"] == 1


def test_seated_people_are_sofa_occupants_and_skipped_in_h_prime():
    others = (agent("adult", 6.0, 4.0, 0.0, posture="sitting"),  # 1 m, faces away
              agent("adult", 5.0, 1.0, 90.0),  # 3 m to the right, facing the robot
              agent("child", 3.0, 4.0, 90.0, posture="lying"))  # 2 m behind
    f = scene_features(scene(others=others))
    assert f["Number of people sitting/laying in sofa?"] == 2 and f["Number of people"] == 3
    assert f["Distance to closest human"] == approx(1.0)
    assert f["Distance to 2nd closest human"] == approx(2.0) and f["Distance to 3rd closest human"] == approx(3.0)
    assert f["Direction to 3rd closest human"] == approx(90.0)
    # H' holds only the standing adult: it is "the closest human" for the robot-facing features.
    assert f["Direction from closest human to robot"] == approx(0.0, abs=1e-9)
    assert f["Closest human facing robot?"] == 1 and f["2nd closest human facing robot?"] == 0
    # A lying child is still a child.
    assert f["Number of children"] == 1 and f["Distance to closest child"] == approx(2.0)


def test_only_seated_people_leave_direction_from_closest_human_absent():
    f = scene_features(scene(others=(agent("adult", 6.0, 4.0, 180.0, posture="sitting"),)))
    assert f["Distance to closest human"] == approx(1.0)
    assert f["Direction from closest human to robot"] == 1000 and f["Closest human facing robot?"] == 0


def test_music_flag_and_work_radius():
    f = scene_features(scene(music=True, work_radius=2.25))
    assert f["Music playing?"] == 1 and f["Robot work radius"] == 2.25


def test_ranking_by_distance_and_directions():
    others = (agent("adult", 8.0, 4.0, 180.0), agent("adult", 5.0, 5.0, -90.0), agent("adult", 3.0, 4.0, 0.0))
    f = scene_features(scene(others=others))
    assert [f[f"Distance to {k} human"] for k in ("closest", "2nd closest", "3rd closest")] == approx([1, 2, 3])
    assert [f[f"Direction to {k} human"] for k in ("closest", "2nd closest", "3rd closest")] == approx([270, 180, 0])
    assert [f[f"Robot facing {k} human?"] for k in ("closest", "2nd closest", "3rd closest")] == [0, 0, 1]
    assert f["Closest human facing robot?"] == 1 and f["2nd closest human facing robot?"] == 1
    assert f["3d closest human facing robot?"] == 1


def test_scene_terms():
    others = (agent("adult", 6.0, 4.0, posture="sitting"), agent("adult", 5.0, 5.4, posture="sitting"),
              agent("child", 9.0, 4.0), agent("dog", 5.5, 4.0))
    t = scene_terms(scene(others=others, furniture=(table("conference_table", 5.5, 4.5),), width=10, depth=8))
    assert t == {"seated people": 2.0, "people per 10 m2": approx(3 * 10 / 80), "people near robot": 2.0,
                 "meeting": 1.0}
    assert scene_terms(scene(others=others))["meeting"] == 0  # no conference table
    one_seated = (agent("adult", 6.0, 4.0, posture="sitting"), agent("child", 5.0, 5.0, posture="sitting"))
    assert scene_terms(scene(others=one_seated, furniture=(table("conference_table", 5, 5),)))["meeting"] == 0
    assert scene_terms(scene()) == {"seated people": 0, "people per 10 m2": 0, "people near robot": 0, "meeting": 0}


def test_features_survive_json_round_trip():
    config = scene(others=ring(7.0, 4.0, 0.8, 3) + (agent("dog", 4.0, 4.0),), groups=(Group(7.0, 4.0, 0.8),),
                   music=True)
    from edd_sim.scene.scene_config import SceneConfig

    assert scene_features(SceneConfig.from_json(config.to_json())) == scene_features(config)
    assert facing_point(0, 0, 1, 1) == approx(45.0)
