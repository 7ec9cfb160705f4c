"""The private parts of pyrender that render/scene.py relies on, pinned: a pyrender that changes them fails here.

pyrender has no public way to update a drawn primitive's vertices in place
(rebuilding the mesh each frame costs about 1 ms of Python), so
``_upload_vertices`` overwrites the vertex buffer pyrender made, found through
``Primitive._vaid`` (None until pyrender adds it to a context) and
``Primitive._buffers`` (the vertex buffer first), laid out as pyrender's
``_add_to_context`` lays it out: positions then RGBA, per vertex, float32, for a
primitive with no normals, tangents or texture coordinates.
"""

from __future__ import annotations

import inspect

import numpy as np
import pyrender
from OpenGL.GL import GL_ARRAY_BUFFER, glBindBuffer, glGetBufferSubData
from pins import checked_against
from pyrender.constants import RenderFlags

from evorobogami.render.context import offscreen_context
from evorobogami.render.scene import RobotScene
from evorobogami.sim.design import neutral_design
from evorobogami.sim.environments import load_environment
from evorobogami.sim.morphology import build_morphology
from evorobogami.sim.simulation import rest_pose_transforms


def _vertex_buffer(primitive: pyrender.Primitive) -> np.ndarray:
    """With the context current: what the primitive's vertex buffer holds, one row a vertex."""
    vertices = len(primitive.positions)
    glBindBuffer(GL_ARRAY_BUFFER, primitive._buffers[0])
    raw = glGetBufferSubData(GL_ARRAY_BUFFER, 0, vertices * 7 * 4)
    glBindBuffer(GL_ARRAY_BUFFER, 0)
    return np.frombuffer(bytes(raw), dtype=np.float32).reshape(vertices, 7)


def test_a_drawn_primitives_vertex_buffer_is_its_first_buffer_positions_then_rgba() -> None:
    checked_against("pyrender-maintained", "1.0.1")
    source = inspect.getsource(pyrender.Primitive._add_to_context)
    assert "self._vaid = glGenVertexArrays(1)" in source and "self._buffers.append(vertexbuffer)" in source
    design = neutral_design()
    morphology = build_morphology(design)
    scene = RobotScene(morphology, load_environment("ground"), width=32, height=24, supersample=1)
    transforms = rest_pose_transforms(morphology)
    scene.set_part_transforms(transforms)
    assert scene._robot_node is not None
    primitive = scene._robot_node.mesh.primitives[0]
    assert primitive._vaid is None and primitive._buffers == []  # not in a context before it is drawn
    assert primitive.normals is None and primitive.texcoord_0 is None and primitive.tangents is None
    scene.render()
    assert primitive._vaid is not None and len(primitive._buffers) >= 1

    seen: list[np.ndarray] = []
    flags = int(RenderFlags.FLAT)
    offscreen_context().render(scene.scene, 32, 24, flags, before=lambda: seen.append(_vertex_buffer(primitive)))
    expected = np.hstack([primitive.positions, primitive.color_0]).astype(np.float32)
    assert np.array_equal(seen[0], expected)

    # Moved in place: the same buffer now holds the new positions (what _upload_vertices writes).
    moved = transforms.copy()
    moved[:, 2, 3] += 0.05
    scene.set_part_transforms(moved)
    scene.render()
    offscreen_context().render(scene.scene, 32, 24, flags, before=lambda: seen.append(_vertex_buffer(primitive)))
    assert np.array_equal(seen[1][:, :3], primitive.positions) and not np.array_equal(seen[1], seen[0])
