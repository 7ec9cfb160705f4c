"""The robot as a mesh file, for inspection or fabrication: GLB (a scene, one node per part) or STL (one mesh).

Parts are at the start pose with the body centred on the origin (metres, +x
forward, +y left, +z up), coloured as in the pictures (GLB only: STL has no
colour).
"""

from __future__ import annotations

from pathlib import Path

import trimesh

from evorobogami.render.errors import RenderError
from evorobogami.render.files import write_output
from evorobogami.render.robot_mesh import part_boxes, part_colours_srgb
from evorobogami.render.stills import resolve_morphology
from evorobogami.sim.design import Design
from evorobogami.sim.morphology import Morphology

MESH_SUFFIXES = (".glb", ".stl")


def robot_scene(design: Design | Morphology) -> trimesh.Scene:
    """A trimesh scene with one named, coloured box per rigid part, posed at the start (body at the origin)."""
    from evorobogami.sim.simulation import rest_pose_transforms

    morphology = resolve_morphology(design)
    scene = trimesh.Scene()
    transforms = rest_pose_transforms(morphology)
    parts = zip(morphology.parts, part_boxes(morphology), part_colours_srgb(morphology), transforms, strict=True)
    for part, box, colour, transform in parts:
        assert isinstance(box.visual, trimesh.visual.ColorVisuals)  # a new box's colours are per face
        box.visual.face_colors = (*colour, 255)
        scene.add_geometry(box, node_name=part.name, geom_name=part.name, transform=transform)
    return scene


def mesh_bytes(design: Design | Morphology, suffix: str) -> bytes:
    """The robot encoded as ``suffix`` ('.glb' or '.stl')."""
    scene = robot_scene(design)
    if suffix == ".glb":
        return bytes(scene.export(file_type="glb"))
    if suffix == ".stl":
        return bytes(scene.to_mesh().export(file_type="stl"))
    raise RenderError(f"mesh export writes {' or '.join(MESH_SUFFIXES)}, not '{suffix}'")


def export_mesh(design: Design | Morphology, path: str | Path) -> Path:
    """Write the robot to ``path``; its suffix (.glb or .stl) picks the format. Returns the path."""
    target = Path(path)
    return write_output(target, mesh_bytes(design, target.suffix.lower()))
