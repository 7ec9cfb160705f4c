"""Morphology: parts, masses, leg positions, gait groups, features; environment names."""

import re

import pytest

from evorobogami.sim.design import Design, neutral_design, set_allele
from evorobogami.sim.environments import load_environment
from evorobogami.sim.errors import DesignError, UnknownEnvironmentError
from evorobogami.sim.morphology import build_morphology, features, part_path_of_allele


def _design(num_legs, mirrored=False, links=((4, 1.0), (4, 1.0), (4, 1.0))):
    return Design.make(body_shape=4, body_scale=(1, 1, 1), mirrored_layout=mirrored, legs=[links] * num_legs)


def test_neutral_parts_have_the_catalogue_sizes_and_density():
    morphology = build_morphology(neutral_design())
    body = morphology.parts[0]
    assert body.size_m == pytest.approx((0.10, 0.05, 0.04))
    assert body.mass_kg == pytest.approx(10 * 5 * 4 * 2.5 / 1000)
    link = morphology.parts[1]
    assert link.size_m == pytest.approx((0.01, 0.04, 0.02))
    assert link.mass_kg == pytest.approx(1 * 4 * 2 * 2.5 / 1000)
    assert len(morphology.parts) == 1 + 4 * 3
    assert morphology.total_mass_kg == pytest.approx(0.5 + 12 * 0.02)


def test_legs_hang_straight_down_from_the_middle_of_the_body_sides():
    morphology = build_morphology(neutral_design())
    for leg in range(4):
        hip, *_rest, foot = morphology.joint_parts(leg)
        hip_part, foot_part = morphology.parts[hip], morphology.parts[foot]
        assert hip_part.rest_center_m[2] == pytest.approx(-0.01)  # top of the link at the body's mid z
        assert foot_part.rest_center_m[0] == pytest.approx(hip_part.rest_center_m[0])
        assert abs(hip_part.rest_center_m[1]) > 0.025  # outside the 5 cm wide body
    assert morphology.leg_lengths_cm == pytest.approx((6.0, 6.0, 6.0, 6.0))


def test_front_left_leg_is_at_the_front_on_the_left():
    for num_legs in (2, 3, 4, 5, 6):
        for mirrored in (False, True):
            morphology = build_morphology(_design(num_legs, mirrored))
            hips = [morphology.parts[morphology.joint_parts(leg)[0]].rest_center_m for leg in range(num_legs)]
            left = [leg for leg in range(num_legs) if hips[leg][1] > 0]
            assert morphology.front_left_leg in left
            assert hips[morphology.front_left_leg][0] == max(hips[leg][0] for leg in left)


def test_odd_layouts_mirror_which_side_has_more_legs():
    plain, mirrored = build_morphology(_design(3)), build_morphology(_design(3, mirrored=True))
    assert sum(side > 0 for side in plain.leg_sides) == 2
    assert sum(side > 0 for side in mirrored.leg_sides) == 1
    # The flag is ignored for even leg counts.
    assert build_morphology(_design(4, True)).leg_fractions == build_morphology(_design(4)).leg_fractions


def test_gait_groups_alternate_clockwise_from_the_front_left_leg():
    # 4 legs (FL, BL, BR, FR): {FL, BR} / {BL, FR}, as in the reference code.
    assert build_morphology(_design(4)).gait_groups == (0, 1, 0, 1)
    # 6 legs (FL, ML, BL, BR, MR, FR): {FL, BL, MR} / {ML, BR, FR}, as in the reference code.
    assert build_morphology(_design(6)).gait_groups == (0, 1, 0, 1, 0, 1)
    # 3 legs (FL, MR, BL): clockwise FL, MR, BL -> {FL, BL} / {MR} (the paper's rule).
    assert build_morphology(_design(3)).gait_groups == (0, 1, 0)


def test_features_are_body_length_and_leg_length_spread_normalised():
    assert features(neutral_design()) == pytest.approx(((10 - 5) / 18, 0.0))
    uneven = Design.make(
        body_shape=3, body_scale=(1.5, 1, 1), mirrored_layout=False,
        legs=[[(7, 1.5), (7, 1.5)], [(4, 0.5), (4, 0.5)]],
    )
    # Body 30 cm clamps to 1; legs 30 cm and 2 cm -> std 14 cm clamps to 1.
    assert features(uneven) == (1.0, 1.0)
    half = Design.make(body_shape=1, body_scale=(1, 1, 1), mirrored_layout=False,
                       legs=[[(1, 1.0), (1, 1.0)], [(1, 1.0), (6, 1.0)]])
    # Legs 8 and 11 cm -> population std 1.5 cm.
    assert features(half) == pytest.approx(((10 - 5) / 18, 0.15))


def test_unknown_environment_names_the_allowed_ones():
    allowed = "allowed: ground, sine, valley, practice, sine-smooth, valley-wide"
    with pytest.raises(UnknownEnvironmentError, match=allowed):
        load_environment("moon")


@pytest.mark.parametrize(
    ("num_legs", "mirrored", "positions"),
    [
        (2, False, ["middle left", "middle right"]),
        (3, False, ["front left", "middle right", "rear left"]),
        (3, True, ["front right", "middle left", "rear right"]),
        (4, False, ["front left", "rear left", "rear right", "front right"]),
        (5, True, ["front right", "rear right", "rear left", "front left", "middle right"]),
        (6, False, ["front left", "middle left", "rear left", "rear right", "middle right", "front right"]),
    ],
)
def test_legs_are_named_by_where_they_sit(num_legs, mirrored, positions):
    design = set_allele(set_allele(neutral_design(), "num_legs", num_legs), "mirrored_layout", mirrored)
    morphology = build_morphology(design)
    assert [morphology.leg_position(leg) for leg in range(num_legs)] == positions
    # The name agrees with the geometry: front legs ahead of the body's centre, left legs at +y.
    for leg, name in enumerate(positions):
        x, y, _ = morphology.parts[morphology.joint_parts(leg)[0]].rest_center_m
        assert (y > 0) == name.endswith("left")
        if name.startswith("front"):
            assert x > 0
        if name.startswith("rear"):
            assert x < 0


def test_part_paths_name_the_body_a_leg_or_a_link():
    morphology = build_morphology(neutral_design())
    assert morphology.parts_at("body") == (0,)
    assert morphology.parts_at("legs[2]") == tuple(morphology.joint_parts(2))
    assert morphology.parts_at("legs[2].links[1]") == (morphology.joint_parts(2)[1],)
    alleles = ("body_scale.x", "num_legs", "legs[2].num_links", "legs[2].links[1].shape")
    assert [part_path_of_allele(p) for p in alleles] == ["body", None, "legs[2]", "legs[2].links[1]"]


@pytest.mark.parametrize(
    ("path", "message"),
    [
        ("legs[4]", "the design has 4 legs (legs[0] to legs[3])"),
        ("legs[0].links[3]", "legs[0] has 3 links (links[0] to links[2])"),
        ("legs[-1]", "malformed"),
        ("wheel", "malformed"),
    ],
)
def test_a_bad_part_path_says_what_is_wrong(path, message):
    with pytest.raises(DesignError, match=re.escape(message)):
        build_morphology(neutral_design()).parts_at(path)
