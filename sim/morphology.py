"""Morphology: the rigid parts a design builds, where its legs go, and its features.

Body frame: origin at the body's centre, +x forward, +y left, +z up. Legs hang
straight down from the middle of the body's z, on the outside of its left or
right face, at the outline fractions the reference implementation fixes per
leg count (``LEG_POSITIONS``): [0, 0.5] runs from front-left to back-left along
the left side, [0.5, 1] from back-right to front-right along the right side.
Each link's frame is at its centre; its joint (a revolute about +y) is at its
top end, the next link's joint at its bottom end.

Gait groups follow the paper's rule: starting from the front-left leg, legs
are numbered clockwise (seen from above, front up) and given groups 0, 1, 0, 1...
For 2, 4 and 6 legs this equals the reference code's groups; for 3 and 5 legs
the reference code used other groups, and the paper's text is followed here.

Features (MAP-Elites), in cm and normalised to [0, 1] with clamping:
body length along x over [5, 23] cm; population standard deviation of the leg
lengths (sum of a leg's link lengths) over [0, 10] cm.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from evorobogami.sim.design import Design
from evorobogami.sim.errors import DesignError
from evorobogami.sim.parts import BODY_SHAPES_CM, LINK_SHAPES_CM, box_mass_kg, cm_to_m

LEG_POSITIONS: dict[int, tuple[float, ...]] = {
    2: (0.25, 0.75),
    3: (0.01, 0.75, 0.49),
    4: (0.01, 0.49, 0.51, 0.99),
    5: (0.01, 0.49, 0.51, 0.99, 0.25),
    6: (0.01, 0.25, 0.49, 0.51, 0.75, 0.99),
}

BODY_LENGTH_RANGE_CM = (5.0, 23.0)
LEG_LENGTH_STD_RANGE_CM = (0.0, 10.0)


@dataclass(frozen=True, slots=True)
class Part:
    """One rigid box. ``parent`` indexes ``Morphology.parts`` (-1 for the body)."""

    name: str
    size_m: tuple[float, float, float]
    mass_kg: float
    parent: int
    leg: int  # -1 for the body
    link: int  # -1 for the body
    joint_in_parent_m: tuple[float, float, float]  # joint position in the parent's centre frame
    rest_center_m: tuple[float, float, float]  # centre in the body frame, legs straight down


@dataclass(frozen=True, slots=True)
class Morphology:
    design: Design
    parts: tuple[Part, ...]
    leg_fractions: tuple[float, ...]
    leg_sides: tuple[int, ...]  # +1 left, -1 right
    front_left_leg: int
    gait_groups: tuple[int, ...]  # 0 or 1 per leg
    body_length_cm: float
    leg_lengths_cm: tuple[float, ...]

    @property
    def body_size_m(self) -> tuple[float, float, float]:
        return self.parts[0].size_m

    @property
    def total_mass_kg(self) -> float:
        return sum(part.mass_kg for part in self.parts)

    @property
    def num_joints(self) -> int:
        return len(self.parts) - 1

    def joint_parts(self, leg: int) -> list[int]:
        """Indices into ``parts`` of a leg's links, hip first."""
        return [i for i, part in enumerate(self.parts) if part.leg == leg]

    def leg_position(self, leg: int) -> str:
        """Where leg ``leg`` (0-based) sits on the body, as a participant would say it: 'front left', 'rear right'.

        Read from the leg's outline fraction, so it follows the leg count and the
        layout flag: along its side, the front third is 'front', the back third 'rear'.
        """
        fraction = self.leg_fractions[leg]
        side = "left" if self.leg_sides[leg] == 1 else "right"
        # 0 at the front of its side, 1 at the back (the left side runs front to back, the right back to front).
        along = fraction / 0.5 if side == "left" else 1.0 - (fraction - 0.5) / 0.5
        where = "front" if along < 1 / 3 else "rear" if along > 2 / 3 else "middle"
        return f"{where} {side}"

    def parts_at(self, path: str) -> tuple[int, ...]:
        """Indices into ``parts`` of the part a path names: 'body', 'legs[2]' (its links), 'legs[2].links[1]'.

        Paths are 0-based, as in the design's error messages; a bad one raises
        ``DesignError`` naming what is wrong.
        """
        match = re.fullmatch(r"body|legs\[(\d+)\](?:\.links\[(\d+)\])?", path.strip())
        if match is None:
            raise DesignError(f"part path '{path}': malformed (examples: body, legs[2], legs[2].links[1])")
        if match.group(1) is None:
            return (0,)
        leg, legs = int(match.group(1)), self.design.num_legs
        if leg >= legs:
            raise DesignError(f"part path '{path}': the design has {legs} legs (legs[0] to legs[{legs - 1}])")
        links = self.joint_parts(leg)
        if match.group(2) is None:
            return tuple(links)
        link = int(match.group(2))
        if link >= len(links):
            raise DesignError(
                f"part path '{path}': legs[{leg}] has {len(links)} links (links[0] to links[{len(links) - 1}])"
            )
        return (links[link],)

    def part_colours(self) -> list[str]:
        """'body', 'front_left' or 'leg' per part (render/ maps these to colours)."""
        return [
            "body" if part.leg < 0 else ("front_left" if part.leg == self.front_left_leg else "leg")
            for part in self.parts
        ]


def part_path_of_allele(allele_path: str) -> str | None:
    """The part an allele shapes, as a ``Morphology.parts_at`` path; None for the leg count and the layout flag.

    'body_scale.x' -> 'body', 'legs[2].num_links' -> 'legs[2]', 'legs[2].links[1].shape' -> 'legs[2].links[1]'.
    """
    if allele_path.startswith("body_"):
        return "body"
    match = re.match(r"legs\[\d+\](?:\.links\[\d+\])?", allele_path)
    return match.group(0) if match is not None else None


def leg_fractions(design: Design) -> tuple[float, ...]:
    fractions = LEG_POSITIONS[design.num_legs]
    if design.mirrored_layout and design.num_legs % 2 == 1:
        # Mirror left <-> right: the fraction f on one side maps to 1 - f on the other.
        fractions = tuple(1.0 - f for f in fractions)
    return fractions


def _clockwise_groups(fractions: tuple[float, ...]) -> tuple[int, tuple[int, ...]]:
    left = [i for i, f in enumerate(fractions) if f < 0.5]
    front_left = min(left, key=lambda i: fractions[i])
    start = fractions[front_left]
    # Fractions run counter-clockwise seen from above; clockwise is decreasing fraction.
    order = sorted(range(len(fractions)), key=lambda i: (start - fractions[i]) % 1.0)
    groups = [0] * len(fractions)
    for rank, leg in enumerate(order):
        groups[leg] = rank % 2
    return front_left, tuple(groups)


def _link_size_cm(shape: int, length_scale: float) -> tuple[float, float, float]:
    x, y, z = LINK_SHAPES_CM[shape]
    return (x, y, z * length_scale)


def build_morphology(design: Design) -> Morphology:
    body_cm = tuple(d * s for d, s in zip(BODY_SHAPES_CM[design.body_shape], design.body_scale, strict=True))
    length_cm, width_cm, _ = body_cm
    parts = [
        Part(
            name="body",
            size_m=tuple(cm_to_m(v) for v in body_cm),  # type: ignore[arg-type]
            mass_kg=box_mass_kg(body_cm),  # type: ignore[arg-type]
            parent=-1,
            leg=-1,
            link=-1,
            joint_in_parent_m=(0.0, 0.0, 0.0),
            rest_center_m=(0.0, 0.0, 0.0),
        )
    ]
    fractions = leg_fractions(design)
    sides = []
    leg_lengths = []
    for leg_index, (leg, fraction) in enumerate(zip(design.legs, fractions, strict=True)):
        side = 1 if fraction < 0.5 else -1
        sides.append(side)
        along = fraction / 0.5 if side == 1 else (fraction - 0.5) / 0.5
        x_cm = length_cm / 2 - along * length_cm if side == 1 else -length_cm / 2 + along * length_cm
        link_sizes = [_link_size_cm(link.shape, link.length_scale) for link in leg.links]
        # Outside the body's side face, so the leg never starts inside the body.
        y_cm = side * (width_cm / 2 + max(size[1] for size in link_sizes) / 2)
        leg_lengths.append(sum(size[2] for size in link_sizes))
        top_z_cm = 0.0
        parent = 0
        for link_index, size in enumerate(link_sizes):
            joint = (x_cm, y_cm, 0.0) if link_index == 0 else (0.0, 0.0, -link_sizes[link_index - 1][2] / 2)
            parts.append(
                Part(
                    name=f"leg{leg_index}_link{link_index}",
                    size_m=tuple(cm_to_m(v) for v in size),  # type: ignore[arg-type]
                    mass_kg=box_mass_kg(size),
                    parent=parent,
                    leg=leg_index,
                    link=link_index,
                    joint_in_parent_m=tuple(cm_to_m(v) for v in joint),  # type: ignore[arg-type]
                    rest_center_m=tuple(cm_to_m(v) for v in (x_cm, y_cm, top_z_cm - size[2] / 2)),  # type: ignore[arg-type]
                )
            )
            top_z_cm -= size[2]
            parent = len(parts) - 1
    front_left, groups = _clockwise_groups(fractions)
    return Morphology(
        design=design,
        parts=tuple(parts),
        leg_fractions=fractions,
        leg_sides=tuple(sides),
        front_left_leg=front_left,
        gait_groups=groups,
        body_length_cm=length_cm,
        leg_lengths_cm=tuple(leg_lengths),
    )


def features(design: Design | Morphology) -> tuple[float, float]:
    """The two MAP-Elites features, normalised to [0, 1]: body length, leg-length std."""
    morphology = design if isinstance(design, Morphology) else build_morphology(design)
    return normalise_features(morphology.body_length_cm, float(np.std(morphology.leg_lengths_cm)))


def normalise_features(body_length_cm: float, leg_length_std_cm: float) -> tuple[float, float]:
    (l_lo, l_hi), (s_lo, s_hi) = BODY_LENGTH_RANGE_CM, LEG_LENGTH_STD_RANGE_CM
    return (
        float(np.clip((body_length_cm - l_lo) / (l_hi - l_lo), 0.0, 1.0)),
        float(np.clip((leg_length_std_cm - s_lo) / (s_hi - s_lo), 0.0, 1.0)),
    )
