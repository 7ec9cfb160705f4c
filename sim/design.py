"""The design schema: one robot, as a readable JSON object and as a genome vector.

JSON form (schema version 1), centimetre-free because every size is a scale
of a catalogue part (``sim.parts``)::

    {"schema_version": 1, "body_shape": 4,
     "body_scale": {"x": 1.0, "y": 1.0, "z": 1.0},
     "num_legs": 4, "mirrored_layout": false,
     "legs": [{"num_links": 3,
               "links": [{"shape": 4, "length_scale": 1.0}, ...]}, ...]}

Genome form: the authors' encoding (../shared/reference-implementation.md).
Every gene is in [0, 1]; order body shape, body scale x, y, z, number of legs,
layout flag, then per leg its number of links followed by (link shape, link
length scale) per link, packed, at most 48 genes used, stored 53 long with the
unused tail ignored. Whole numbers decode as ``floor(g * count)`` clamped to the
last value, scales as ``0.5 + g``, the flag as ``g > 0.5``.

Encoding picks, inside each whole-number gene's bin, the neutral value 0.5 when
the bin holds it and otherwise the bin's centre, so the neutral design encodes
to all 0.5 and ``design_from_genome(design_to_genome(d)) == d`` exactly (the
scale round trip ``(s - 0.5) + 0.5`` is exact in binary floating point for
every s in [0.5, 1.5]).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from evorobogami.fields import is_number, is_whole
from evorobogami.files import MIB, read_user_json
from evorobogami.sim.errors import DesignError
from evorobogami.sim.parts import BODY_SHAPES_CM, LEG_COUNTS, LINK_COUNTS, LINK_SHAPES_CM, SCALE_RANGE

SCHEMA_VERSION = 1
MAX_DESIGN_FILE_BYTES = MIB  # a design is a few hundred bytes; refuse anything bigger before reading it
GENOME_LENGTH = 53
MAX_USED_GENES = 6 + max(LEG_COUNTS) * (1 + 2 * max(LINK_COUNTS))

BODY_SHAPE_IDS = tuple(sorted(BODY_SHAPES_CM))
LINK_SHAPE_IDS = tuple(sorted(LINK_SHAPES_CM))

_TOP_FIELDS = {"schema_version", "body_shape", "body_scale", "num_legs", "mirrored_layout", "legs", "name"}
_REQUIRED_TOP = _TOP_FIELDS - {"name"}


@dataclass(frozen=True, slots=True)
class Link:
    shape: int
    length_scale: float


@dataclass(frozen=True, slots=True)
class Leg:
    links: tuple[Link, ...]

    @property
    def num_links(self) -> int:
        return len(self.links)


@dataclass(frozen=True, slots=True)
class Design:
    """A validated robot design. Build it through ``design_from_dict`` or ``Design.make``."""

    body_shape: int
    body_scale: tuple[float, float, float]
    mirrored_layout: bool
    legs: tuple[Leg, ...]

    @property
    def num_legs(self) -> int:
        return len(self.legs)

    @staticmethod
    def make(
        *,
        body_shape: int,
        body_scale: Sequence[float],
        mirrored_layout: bool,
        legs: Sequence[Sequence[tuple[int, float]]],
    ) -> Design:
        """Build and validate from plain values: ``legs`` is per leg a list of (shape, scale)."""
        return design_from_dict(
            {
                "schema_version": SCHEMA_VERSION,
                "body_shape": body_shape,
                "body_scale": dict(zip("xyz", body_scale, strict=True)),
                "num_legs": len(legs),
                "mirrored_layout": mirrored_layout,
                "legs": [
                    {"num_links": len(leg), "links": [{"shape": s, "length_scale": k} for s, k in leg]}
                    for leg in legs
                ],
            }
        )


# ---------------------------------------------------------------- validation


def _fail(field: str, problem: str) -> DesignError:
    return DesignError(f"design field '{field}': {problem}")


def _check_keys(obj: Any, field: str, required: set[str], allowed: set[str]) -> dict[str, Any]:
    if not isinstance(obj, dict):
        raise _fail(field, f"expected an object, got {type(obj).__name__}")
    missing = sorted(required - obj.keys())
    if missing:
        raise _fail(f"{field}.{missing[0]}" if field else missing[0], "missing")
    unknown = sorted(obj.keys() - allowed)
    if unknown:
        name = f"{field}.{unknown[0]}" if field else unknown[0]
        raise _fail(name, f"unknown field (allowed: {', '.join(sorted(allowed))})")
    return obj


def _whole(value: Any, field: str, allowed: Sequence[int]) -> int:
    # A JSON true is not a shape ID (is_number refuses bools); 2.0 is 2.
    if not is_number(value, finite=False):
        raise _fail(field, f"expected an integer in {_describe(allowed)}, got {json.dumps(value)}")
    if isinstance(value, float) and (math.isnan(value) or not value.is_integer()):
        raise _fail(field, f"expected an integer in {_describe(allowed)}, got {value}")
    if int(value) not in allowed:
        raise _fail(field, f"{int(value)} is out of range (allowed: {_describe(allowed)})")
    return int(value)


def _scale(value: Any, field: str) -> float:
    lo, hi = SCALE_RANGE
    if not is_number(value, finite=False):
        raise _fail(field, f"expected a number in [{lo}, {hi}], got {json.dumps(value)}")
    number = float(value)
    if math.isnan(number):
        raise _fail(field, f"NaN is not allowed (allowed: a number in [{lo}, {hi}])")
    if not lo <= number <= hi:
        raise _fail(field, f"{number} is out of range (allowed: [{lo}, {hi}])")
    return number


def _describe(allowed: Sequence[int]) -> str:
    values = list(allowed)
    if values == list(range(values[0], values[-1] + 1)) and len(values) > 2:
        return f"{values[0]}-{values[-1]}"
    return ", ".join(str(v) for v in values)


def design_from_dict(data: Any) -> Design:
    """Validate a JSON-form design; raises ``DesignError`` naming the first bad field."""
    data = _check_keys(data, "", _REQUIRED_TOP, _TOP_FIELDS)
    version = data["schema_version"]
    if not is_whole(version) or version != SCHEMA_VERSION:  # JSON true == 1 in Python
        raise _fail("schema_version", f"{json.dumps(version)} is not supported (allowed: {SCHEMA_VERSION})")
    if "name" in data and not isinstance(data["name"], str):
        raise _fail("name", "expected a string")
    body_shape = _whole(data["body_shape"], "body_shape", BODY_SHAPE_IDS)
    scale_obj = _check_keys(data["body_scale"], "body_scale", {"x", "y", "z"}, {"x", "y", "z"})
    body_scale = tuple(_scale(scale_obj[axis], f"body_scale.{axis}") for axis in "xyz")
    num_legs = _whole(data["num_legs"], "num_legs", LEG_COUNTS)
    mirrored = data["mirrored_layout"]
    if not isinstance(mirrored, bool):
        raise _fail("mirrored_layout", f"expected true or false, got {json.dumps(mirrored)}")
    legs_data = data["legs"]
    if not isinstance(legs_data, list):
        raise _fail("legs", f"expected a list of {num_legs} legs, got {type(legs_data).__name__}")
    if len(legs_data) != num_legs:
        raise _fail("legs", f"has {len(legs_data)} legs but num_legs is {num_legs}")
    legs = []
    for i, raw_leg in enumerate(legs_data):
        where = f"legs[{i}]"
        leg_data = _check_keys(raw_leg, where, {"num_links", "links"}, {"num_links", "links"})
        num_links = _whole(leg_data["num_links"], f"{where}.num_links", LINK_COUNTS)
        links_data = leg_data["links"]
        if not isinstance(links_data, list):
            raise _fail(f"{where}.links", f"expected a list of {num_links} links")
        if len(links_data) != num_links:
            raise _fail(f"{where}.links", f"has {len(links_data)} links but num_links is {num_links}")
        links = []
        for j, raw_link in enumerate(links_data):
            at = f"{where}.links[{j}]"
            link_data = _check_keys(raw_link, at, {"shape", "length_scale"}, {"shape", "length_scale"})
            links.append(
                Link(
                    shape=_whole(link_data["shape"], f"{at}.shape", LINK_SHAPE_IDS),
                    length_scale=_scale(link_data["length_scale"], f"{at}.length_scale"),
                )
            )
        legs.append(Leg(links=tuple(links)))
    return Design(body_shape=body_shape, body_scale=body_scale, mirrored_layout=mirrored, legs=tuple(legs))  # type: ignore[arg-type]


def design_to_dict(design: Design) -> dict[str, Any]:
    """The JSON form of a design (inverse of ``design_from_dict``)."""
    return {
        "schema_version": SCHEMA_VERSION,
        "body_shape": design.body_shape,
        "body_scale": dict(zip("xyz", design.body_scale, strict=True)),
        "num_legs": design.num_legs,
        "mirrored_layout": design.mirrored_layout,
        "legs": [
            {
                "num_links": leg.num_links,
                "links": [{"shape": link.shape, "length_scale": link.length_scale} for link in leg.links],
            }
            for leg in design.legs
        ],
    }


def load_design(path: str | Path) -> Design:
    """Read a design JSON file; every problem (not a file, too big, not UTF-8, bad JSON, bad field) is a DesignError."""
    data = read_user_json(path, what="design file", max_bytes=MAX_DESIGN_FILE_BYTES, error=DesignError)
    try:
        return design_from_dict(data)
    except DesignError as exc:
        raise DesignError(f"{path}: {exc}") from exc


def save_design(design: Design, path: str | Path) -> None:
    Path(path).write_text(json.dumps(design_to_dict(design), indent=2) + "\n", encoding="utf-8")


# ---------------------------------------------------------------- genome form


def _decode_whole(gene: float, allowed: Sequence[int]) -> int:
    index = min(math.floor(gene * len(allowed)), len(allowed) - 1)
    return allowed[max(index, 0)]


def _encode_whole(value: int, allowed: Sequence[int]) -> float:
    count = len(allowed)
    index = list(allowed).index(value)
    low, high = index / count, (index + 1) / count
    if low <= 0.5 < high:
        return 0.5
    return (index + 0.5) / count


def design_from_genome(genome: Sequence[float] | np.ndarray) -> Design:
    """Decode a genome (at least 48 genes in [0, 1]; longer tails are ignored)."""
    genes = np.asarray(genome, dtype=float)
    if genes.ndim != 1:
        raise DesignError(f"genome: expected a flat vector, got shape {genes.shape}")
    if genes.size < MAX_USED_GENES:
        raise DesignError(f"genome: expected at least {MAX_USED_GENES} genes, got {genes.size}")
    if not np.all(np.isfinite(genes)):
        raise DesignError(f"genome: gene {int(np.argmin(np.isfinite(genes)))} is not a finite number")
    if genes.min() < 0.0 or genes.max() > 1.0:
        bad = int(np.argmax((genes < 0.0) | (genes > 1.0)))
        raise DesignError(f"genome: gene {bad} is {genes[bad]}, out of range (allowed: [0, 1])")
    g = [float(v) for v in genes]
    body_shape = _decode_whole(g[0], BODY_SHAPE_IDS)
    body_scale = (0.5 + g[1], 0.5 + g[2], 0.5 + g[3])
    num_legs = _decode_whole(g[4], LEG_COUNTS)
    mirrored = g[5] > 0.5
    cursor = 6
    legs = []
    for _ in range(num_legs):
        num_links = _decode_whole(g[cursor], LINK_COUNTS)
        cursor += 1
        links = []
        for _ in range(num_links):
            links.append(Link(shape=_decode_whole(g[cursor], LINK_SHAPE_IDS), length_scale=0.5 + g[cursor + 1]))
            cursor += 2
        legs.append(Leg(links=tuple(links)))
    return Design(body_shape=body_shape, body_scale=body_scale, mirrored_layout=mirrored, legs=tuple(legs))


def design_to_genome(design: Design) -> np.ndarray:
    """Encode a design as a 53-gene vector (unused tail genes at the neutral 0.5)."""
    genes = [
        _encode_whole(design.body_shape, BODY_SHAPE_IDS),
        design.body_scale[0] - 0.5,
        design.body_scale[1] - 0.5,
        design.body_scale[2] - 0.5,
        _encode_whole(design.num_legs, LEG_COUNTS),
        0.75 if design.mirrored_layout else 0.5,
    ]
    for leg in design.legs:
        genes.append(_encode_whole(leg.num_links, LINK_COUNTS))
        for link in leg.links:
            genes.extend([_encode_whole(link.shape, LINK_SHAPE_IDS), link.length_scale - 0.5])
    genes.extend([0.5] * (GENOME_LENGTH - len(genes)))
    return np.asarray(genes, dtype=float)


def neutral_design() -> Design:
    """Every option at the middle of its range: the genome of all 0.5."""
    return design_from_genome(np.full(GENOME_LENGTH, 0.5))


# ---------------------------------------------------------------- editing, by allele path
# The study app and replay scripts change one allele at a time by its path:
# "body_shape", "body_scale.x", "num_legs", "mirrored_layout", "legs[i].num_links",
# "legs[i].links[j].shape", "legs[i].links[j].length_scale". Adding legs or links
# appends neutral ones (every gene at 0.5); removing them drops the last ones.

NEUTRAL_LINK = Link(shape=LINK_SHAPE_IDS[3], length_scale=1.0)
NEUTRAL_LEG_LINKS = 3


def allele_paths(design: Design) -> list[str]:
    """Every allele path of this design, in genome order."""
    paths = ["body_shape", "body_scale.x", "body_scale.y", "body_scale.z", "num_legs", "mirrored_layout"]
    for i, leg in enumerate(design.legs):
        paths.append(f"legs[{i}].num_links")
        for j in range(leg.num_links):
            paths += [f"legs[{i}].links[{j}].shape", f"legs[{i}].links[{j}].length_scale"]
    return paths


def _check_path(design: Design, path: str) -> list[tuple[str, int | None]]:
    steps = _parse_path(path)
    if path not in allele_paths(design):
        raise DesignError(f"design path '{path}': no such allele in this design (e.g. body_scale.x, legs[0].num_links)")
    return steps


def get_allele(design: Design, path: str) -> Any:
    data = design_to_dict(design)
    for key, index in _check_path(design, path):
        data = data[key] if index is None else data[key][index]
    return data


def set_allele(design: Design, path: str, value: Any) -> Design:
    """A new design with one allele changed; raises DesignError for a bad path or value."""
    data = design_to_dict(design)
    steps = _check_path(design, path)
    if path == "num_legs":
        count = _whole(value, "num_legs", LEG_COUNTS)
        legs = data["legs"][:count]
        while len(legs) < count:
            legs.append(_neutral_leg_dict())
        data["legs"], data["num_legs"] = legs, count
        return design_from_dict(data)
    target = data
    for key, index in steps[:-1]:
        target = target[key] if index is None else target[key][index]
    key, index = steps[-1]
    if key == "num_links":
        count = _whole(value, path, LINK_COUNTS)
        links = target["links"][:count]
        while len(links) < count:
            links.append({"shape": NEUTRAL_LINK.shape, "length_scale": NEUTRAL_LINK.length_scale})
        target["links"], target["num_links"] = links, count
    elif index is None:
        target[key] = value
    else:
        target[key][index] = value
    return design_from_dict(data)


def _neutral_leg_dict() -> dict[str, Any]:
    link = {"shape": NEUTRAL_LINK.shape, "length_scale": NEUTRAL_LINK.length_scale}
    return {"num_links": NEUTRAL_LEG_LINKS, "links": [dict(link) for _ in range(NEUTRAL_LEG_LINKS)]}


def _parse_path(path: str) -> list[tuple[str, int | None]]:
    """'legs[1].links[0].shape' -> [('legs', 1), ('links', 0), ('shape', None)]."""
    steps: list[tuple[str, int | None]] = []
    for part in path.split("."):
        match = re.fullmatch(r"([a-z_]+)(?:\[(\d+)\])?", part)
        if match is None:
            raise DesignError(f"design path '{path}': malformed (example: legs[0].links[1].shape)")
        steps.append((match.group(1), None if match.group(2) is None else int(match.group(2))))
    return steps
