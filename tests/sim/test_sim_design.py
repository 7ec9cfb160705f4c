"""The design schema: JSON and genome forms, round trips, validation, editing."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from evorobogami.sim.design import (
    GENOME_LENGTH,
    Design,
    DesignError,
    allele_paths,
    design_from_dict,
    design_from_genome,
    design_to_dict,
    design_to_genome,
    get_allele,
    load_design,
    neutral_design,
    set_allele,
)

DATA = Path(__file__).resolve().parents[2] / "data" / "designs"
genomes = st.lists(st.floats(0.0, 1.0), min_size=GENOME_LENGTH, max_size=GENOME_LENGTH)


def test_neutral_design_is_every_gene_at_one_half_and_the_middle_of_every_range():
    neutral = neutral_design()
    assert np.array_equal(design_to_genome(neutral), np.full(GENOME_LENGTH, 0.5))
    assert neutral.body_shape == 4  # floor(0.5 * 6) -> the 4th of shapes 1-6
    assert neutral.body_scale == (1.0, 1.0, 1.0)
    assert neutral.num_legs == 4 and not neutral.mirrored_layout
    assert all(leg.num_links == 3 for leg in neutral.legs)
    assert all(link.shape == 4 and link.length_scale == 1.0 for leg in neutral.legs for link in leg.links)
    assert load_design(DATA / "neutral.json") == neutral


def test_shipped_tutorial_design_is_valid_and_not_neutral():
    assert load_design(DATA / "tutorial.json") != neutral_design()


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(genomes)
def test_genome_to_design_to_genome_to_design_is_lossless(genes):
    design = design_from_genome(genes)
    assert design_from_genome(design_to_genome(design)) == design
    assert design_from_dict(json.loads(json.dumps(design_to_dict(design)))) == design
    encoded = design_to_genome(design)
    assert encoded.shape == (GENOME_LENGTH,) and encoded.min() >= 0.0 and encoded.max() <= 1.0


def test_decoding_follows_the_reference_rules():
    genes = np.full(GENOME_LENGTH, 0.5)
    genes[0] = 1.0  # floor(6) clamps to the last body shape
    genes[1] = 0.0  # scale 0.5
    genes[4] = 0.0  # 2 legs
    genes[5] = 0.51  # mirrored
    genes[6] = 0.49  # first leg: 2 links
    design = design_from_genome(genes)
    assert design.body_shape == 6 and design.body_scale[0] == 0.5
    assert design.num_legs == 2 and design.mirrored_layout
    assert design.legs[0].num_links == 2 and design.legs[1].num_links == 3
    # Packed: the second leg's genes start right after the first leg's 2 links.
    genes[6 + 1 + 2 * 2] = 0.0
    assert design_from_genome(genes).legs[1].num_links == 2


def _neutral_dict():
    return design_to_dict(neutral_design())


def _with(path, value):
    data = _neutral_dict()
    target = data
    keys = path.split("/")
    for key in keys[:-1]:
        target = target[int(key)] if key.isdigit() else target[key]
    last = keys[-1]
    if value is _DELETE:
        del target[last]
    else:
        target[int(last) if last.isdigit() else last] = value
    return data


_DELETE = object()


@pytest.mark.parametrize(
    ("path", "value", "expected"),
    [
        ("body_shape", 7, ["body_shape", "out of range", "1-6"]),
        ("body_shape", "big", ["body_shape", "integer", "1-6"]),
        ("body_shape", True, ["body_shape", "integer"]),
        ("body_shape", 2.5, ["body_shape", "integer"]),
        ("body_scale/x", 1.6, ["body_scale.x", "out of range", "[0.5, 1.5]"]),
        ("body_scale/y", float("nan"), ["body_scale.y", "NaN", "[0.5, 1.5]"]),
        ("body_scale/z", "1", ["body_scale.z", "number"]),
        ("body_scale/z", _DELETE, ["body_scale.z", "missing"]),
        ("num_legs", 7, ["num_legs", "out of range", "2-6"]),
        ("num_legs", 3, ["legs", "has 4 legs but num_legs is 3"]),
        ("mirrored_layout", "yes", ["mirrored_layout", "true or false"]),
        ("legs/0/num_links", 4, ["legs[0].num_links", "out of range", "2, 3"]),
        ("legs/1/num_links", 2, ["legs[1].links", "has 3 links but num_links is 2"]),
        ("legs/2/links/1/shape", 0, ["legs[2].links[1].shape", "out of range", "1-7"]),
        ("legs/2/links/1/length_scale", -1, ["legs[2].links[1].length_scale", "out of range"]),
        ("legs/0/links/0/colour", "red", ["legs[0].links[0].colour", "unknown field"]),
        ("wings", 2, ["wings", "unknown field"]),
        ("schema_version", 99, ["schema_version", "not supported", "1"]),
        ("legs", _DELETE, ["legs", "missing"]),
        ("legs", {}, ["legs", "list"]),
    ],
)
def test_every_validation_error_names_the_field_and_the_allowed_values(path, value, expected):
    with pytest.raises(DesignError) as error:
        design_from_dict(_with(path, value))
    message = str(error.value)
    assert "\n" not in message
    for fragment in expected:
        assert fragment in message


def test_a_design_that_is_not_an_object_is_refused():
    with pytest.raises(DesignError, match="expected an object"):
        design_from_dict([1, 2, 3])


def test_load_design_reports_bad_json_with_its_position(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text('{"body_shape": 4,,}')
    with pytest.raises(DesignError, match=r"broken.json: not valid JSON \(line 1"):
        load_design(path)
    with pytest.raises(DesignError, match="cannot read design file"):
        load_design(tmp_path / "absent.json")


@pytest.mark.parametrize(
    ("genes", "expected"),
    [
        (np.full(10, 0.5), "at least 48 genes"),
        (np.full(GENOME_LENGTH, 1.5), "out of range"),
        (np.r_[np.full(GENOME_LENGTH - 1, 0.5), math.nan], "not a finite number"),
        (np.full((2, GENOME_LENGTH), 0.5), "flat vector"),
    ],
)
def test_bad_genomes_are_refused(genes, expected):
    with pytest.raises(DesignError, match=expected):
        design_from_genome(genes)


def test_editing_by_allele_path_adds_neutral_parts_and_validates():
    design = set_allele(neutral_design(), "num_legs", 6)
    assert design.num_legs == 6 and design.legs[5] == neutral_design().legs[0]
    design = set_allele(design, "legs[5].num_links", 2)
    assert design.legs[5].num_links == 2
    design = set_allele(design, "legs[5].links[1].length_scale", 1.25)
    assert get_allele(design, "legs[5].links[1].length_scale") == 1.25
    assert "legs[5].links[2].shape" not in allele_paths(design)
    with pytest.raises(DesignError, match="no such allele"):
        set_allele(design, "legs[5].links[2].shape", 1)
    with pytest.raises(DesignError, match=r"body_scale.x.*out of range"):
        set_allele(design, "body_scale.x", 3.0)
    assert isinstance(set_allele(design, "mirrored_layout", True), Design)
