"""The robot as trimesh geometry: one box per rigid part, in the paper's colours.

Shared by the renderer (which draws these boxes) and the mesh export (which
writes them), so a picture and an exported file show the same robot. Each box
is centred on its part's own frame, as ``Trajectory.transforms`` expects.
"""

from __future__ import annotations

import numpy as np
import trimesh
from evorobogami.sim.morphology import Morphology

# sRGB, 0-255. The paper draws the front-left leg red so a robot's heading can be read at a glance.
PART_COLORS_SRGB: dict[str, tuple[int, int, int]] = {
    "body": (196, 202, 212),
    "leg": (104, 112, 124),
    "front_left": (214, 28, 28),
}


def part_boxes(morphology: Morphology) -> list[trimesh.Trimesh]:
    """One box per part, centred on the part's frame origin, sized in metres."""
    return [trimesh.creation.box(extents=part.size_m) for part in morphology.parts]


def part_colors_srgb(morphology: Morphology) -> list[tuple[int, int, int]]:
    return [PART_COLORS_SRGB[role] for role in morphology.part_colors()]


def box_corners(morphology: Morphology, transforms: np.ndarray) -> np.ndarray:
    """(8 P, 3) world positions of every part's corners, for framing a camera."""
    corners = []
    for part, transform in zip(morphology.parts, transforms, strict=True):
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
        local = signs * (np.asarray(part.size_m) / 2)
        corners.append(local @ transform[:3, :3].T + transform[:3, 3])
    return np.concatenate(corners)
