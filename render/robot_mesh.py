"""The robot as trimesh geometry: one box per rigid part, in the paper's colours.

Shared by the renderer (which draws these boxes) and the mesh export (which
writes them), so a picture and an exported file show the same robot. Each box
is centred on its part's own frame, as ``Trajectory.transforms`` expects.

Colours are chosen to be told apart at a terminal's few pixels: a light grey
body, blue legs, the paper's red front-left leg, and along each leg the links
alternate between a full and a light shade of the leg's colour, so the links
of a straight leg can be counted where no edge between them can be seen.
The part being edited is drawn in ``HIGHLIGHT_SRGB``, a bright yellow that no
other part (nor the floor) comes near, so "the yellow part" is unambiguous.
"""

from __future__ import annotations

from collections.abc import Collection

import numpy as np
import trimesh

from evorobogami.sim.morphology import Morphology

# sRGB, 0-255: per role, the shade of the even links (hip first) and of the odd ones. The paper draws the
# front-left leg red so a robot's heading can be read at a glance.
BODY_SRGB = (222, 226, 232)  # a neutral grey: a cream body would read as yellow next to the highlight
HIGHLIGHT_SRGB = (255, 221, 0)
LINK_SHADES_SRGB: dict[str, tuple[tuple[int, int, int], tuple[int, int, int]]] = {
    "leg": ((60, 145, 250), (165, 212, 255)),
    "front_left": ((235, 40, 36), (255, 160, 145)),
}


def part_boxes(morphology: Morphology) -> list[trimesh.Trimesh]:
    """One box per part, centred on the part's frame origin, sized in metres."""
    return [trimesh.creation.box(extents=part.size_m) for part in morphology.parts]


def part_colours_srgb(morphology: Morphology, highlight: Collection[int] = ()) -> list[tuple[int, int, int]]:
    """One colour per part: the highlight for the parts (indices) in ``highlight``, else the body's, or its
    leg's shade for the link's parity."""
    return [
        HIGHLIGHT_SRGB
        if index in highlight
        else BODY_SRGB
        if role == "body"
        else LINK_SHADES_SRGB[role][part.link % 2]
        for index, (part, role) in enumerate(zip(morphology.parts, morphology.part_colours(), strict=True))
    ]


def box_corners(morphology: Morphology, transforms: np.ndarray) -> np.ndarray:
    """(8 P, 3) world positions of every part's corners, for framing a camera."""
    corners = []
    for part, transform in zip(morphology.parts, transforms, strict=True):
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
        local = signs * (np.asarray(part.size_m) / 2)
        corners.append(local @ transform[:3, :3].T + transform[:3, 3])
    return np.concatenate(corners)
