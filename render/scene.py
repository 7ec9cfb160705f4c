"""A pyrender scene of one robot on one environment, built once and re-posed per frame.

The terrain is ``Environment.mesh()``, the very solid the simulator collides
with, drawn dark with a faint checker texture (``CHECKER_SQUARE_M`` squares) so
motion over it is visible while the light robot stands out from it even at a
terminal's few pixels (the sky is dark too, for the same reason). A row of
pale green chevrons on the line the robot starts on points along +x, the
walking direction (``marking_triangles``). Part poses come from sim (``rest_pose_transforms`` or
``Trajectory.transforms``); the camera looks at a target from a fixed
direction (azimuth from +x towards +y, elevation above the horizon).

Lighting is computed here, per face, and drawn with pyrender's unlit (FLAT)
shader: a sun plus ambient light, Lambert, in sRGB. pyrender's lit shader
costs llvmpipe about 10 ms of CPU a 320x240 frame against 1.5 ms for the
unlit one, and flat boxes need nothing more. What that saves buys 2x2
supersampling (``SUPERSAMPLE``), so edges are smooth.
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Collection

import numpy as np
from PIL import Image

from evorobogami.render.context import MAX_SIZE_PX, check_size, load_osmesa_library, offscreen_context
from evorobogami.render.errors import RenderError
from evorobogami.render.robot_mesh import part_boxes, part_colours_srgb
from evorobogami.sim.environments import Environment
from evorobogami.sim.morphology import Morphology

# pyrender imports OpenGL.GL at import time, which fails obscurely without libOSMesa: check first.
load_osmesa_library()

import pyrender  # noqa: E402
from pyrender.constants import GLTF, RenderFlags  # noqa: E402

CHECKER_SQUARE_M = 0.10
CHECKER_SRGB = ((58, 62, 72), (44, 48, 57))
SKY_SRGB = (22, 25, 33)
# Light arrives from above, from the robot's left and a little ahead, so the faces a camera sees differ in shade.
TO_SUN = np.array([0.2, 0.5, 1.0]) / np.linalg.norm([0.2, 0.5, 1.0])
# A high ambient share: the robot's faces away from the sun stay far lighter than the dark floor.
AMBIENT = 0.62
DIFFUSE = 0.42
FIELD_OF_VIEW_DEG = 40.0
SUPERSAMPLE = 2
SIGHT_CLEARANCE_M = 0.005
ELEVATION_STEP_DEG = 4.0
MAX_ELEVATION_DEG = 80.0
_CHECKER_TEXTURE_PX = 64
# The walking direction (+x) marked on the ground: a row of chevrons (">" pointing along +x) on the line the
# robot starts on, so that forward can be read in any view, however the picture is cut and however it is turned.
MARKING_SRGB = (118, 168, 128)
MARKING_SPACING_M = 0.08
MARKING_HALF_WIDTH_M = 0.025  # each arm of a chevron reaches this far either side of the line
MARKING_DEPTH_M = 0.025  # from the arms' ends to the point, along +x
MARKING_THICKNESS_M = 0.008
MARKING_LIFT_M = 0.002  # above the surface: drawn over it, never into it
# Which part a pixel shows: a robot's parts are 0..P-1; these name the rest when asked for (render_part_ids).
NO_PART_ID = -1
GROUND_ID = -2
MARKING_ID = -3
# The id picture's red channel holds id + 1; the terrain and the marking take the top two values.
_GROUND_RED, _MARKING_RED = 254, 255


def shade(normals: np.ndarray) -> np.ndarray:
    """(N,) brightness in [0, 1] of faces with unit ``normals`` (N, 3) under the sun and ambient light."""
    brightness: np.ndarray = np.clip(AMBIENT + DIFFUSE * np.clip(normals @ TO_SUN, 0.0, None), 0.0, 1.0)
    return brightness


def look_at_pose(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(4, 4) camera-to-world pose at ``eye`` looking at ``target``, +z up (OpenGL camera: looks down -z)."""
    forward = target - eye
    forward = forward / np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right = right / np.linalg.norm(right)
    up = np.cross(right, forward)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = right, up, -forward, eye
    return pose


def view_direction(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """Unit vector from the target towards the camera."""
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


def framing_distance(radius_m: float, aspect: float) -> float:
    """Distance at which a sphere of ``radius_m`` just fits the narrower field of view."""
    half_y = math.radians(FIELD_OF_VIEW_DEG) / 2
    half_x = math.atan(math.tan(half_y) * aspect)
    return radius_m / math.sin(min(half_x, half_y))


def fit_camera(
    points: np.ndarray, azimuth_deg: float, elevation_deg: float, aspect: float, fill: float
) -> tuple[np.ndarray, float]:
    """(target, distance) at which ``points`` (N, 3) seen from this direction span ``fill`` of the view, centred.

    ``fill`` is the share of the image's width or height (whichever binds)
    that the points' projection spans. Fitting the projected box rather than a
    bounding sphere makes a long, flat robot fill a wide view.
    """
    points = np.atleast_2d(np.asarray(points, dtype=float))
    toward_camera = view_direction(azimuth_deg, elevation_deg)
    right = np.cross(-toward_camera, [0.0, 0.0, 1.0])
    right = right / np.linalg.norm(right)
    up = np.cross(right, -toward_camera)
    half_y = math.tan(math.radians(FIELD_OF_VIEW_DEG) / 2) * fill
    half_x = half_y * aspect
    target = (points.min(axis=0) + points.max(axis=0)) / 2
    distance = 1.0
    for _ in range(6):  # perspective makes the fit and the centring depend on each other; a few rounds settle both
        relative = points - target
        x, y, z = relative @ right, relative @ up, relative @ toward_camera
        distance = float(max((z + np.abs(x) / half_x).max(), (z + np.abs(y) / half_y).max()))
        depth = distance - z
        across, high = x / depth, y / depth
        target = target + distance * (
            (across.max() + across.min()) / 2 * right + (high.max() + high.min()) / 2 * up
        )
    return target, distance


def unoccluded_elevation(
    environment: Environment, targets: np.ndarray, distance_m: float, azimuth_deg: float, elevation_deg: float
) -> float:
    """The lowest elevation, from ``elevation_deg`` up in steps, at which the terrain hides none of ``targets``.

    In the Valley, a camera low over the 49 degree slope would see only the
    slope once the robot is down in the V; this raises it just enough.
    """
    along = np.linspace(0.05, 1.0, 24) * distance_m
    targets = np.atleast_2d(np.asarray(targets, dtype=float))
    elevation = elevation_deg
    while elevation < MAX_ELEVATION_DEG:
        rays = targets[:, None, :] + along[None, :, None] * view_direction(azimuth_deg, elevation)
        if np.all(rays[..., 2] > environment.height_at(rays[..., 0], rays[..., 1]) + SIGHT_CLEARANCE_M):
            break
        elevation += ELEVATION_STEP_DEG
    return min(elevation, MAX_ELEVATION_DEG)


def _checker_texture() -> pyrender.Texture:
    half = _CHECKER_TEXTURE_PX // 2
    cells = np.add.outer(np.arange(_CHECKER_TEXTURE_PX) // half, np.arange(_CHECKER_TEXTURE_PX) // half) % 2
    image = np.asarray(CHECKER_SRGB, dtype=np.uint8)[cells]
    sampler = pyrender.Sampler(
        magFilter=GLTF.NEAREST, minFilter=GLTF.LINEAR_MIPMAP_LINEAR, wrapS=GLTF.REPEAT, wrapT=GLTF.REPEAT
    )
    return pyrender.Texture(source=image, source_channels="RGB", sampler=sampler)


def _unlit_material(texture: pyrender.Texture | None = None) -> pyrender.MetallicRoughnessMaterial:
    return pyrender.MetallicRoughnessMaterial(baseColorFactor=(1.0, 1.0, 1.0, 1.0), baseColorTexture=texture)


def _with_alpha(rgb: np.ndarray) -> np.ndarray:
    return np.column_stack([rgb, np.ones(len(rgb))])


def environment_mesh(environment: Environment) -> pyrender.Mesh:
    """The terrain solid, flat-shaded, with the checker projected from above (one texture tile = 2x2 squares).

    Cached per process: a mesh remembers the GL context it was uploaded to, and
    a forked child has a context of its own.
    """
    return _environment_mesh(environment, os.getpid())


@functools.cache
def _environment_mesh(environment: Environment, pid: int) -> pyrender.Mesh:
    solid = environment.mesh()
    positions = solid.vertices[solid.faces].reshape(-1, 3)
    brightness = np.repeat(shade(solid.face_normals), 3)
    primitive = pyrender.Primitive(
        positions=positions,
        texcoord_0=positions[:, :2] / (2 * CHECKER_SQUARE_M),
        color_0=_with_alpha(np.repeat(brightness[:, None], 3, axis=1)),
        material=_unlit_material(_checker_texture()),
    )
    return pyrender.Mesh(primitives=[primitive], name=f"environment:{environment.name}")


@functools.cache
def _environment_silhouette(environment: Environment, pid: int) -> pyrender.Mesh:
    """The terrain in its id colour (``GROUND_ID``): it hides what it hides in the picture, and names no part."""
    positions = environment.mesh().vertices[environment.mesh().faces].reshape(-1, 3)
    return _flat_mesh(positions, _GROUND_RED, f"silhouette:{environment.name}")


def _flat_mesh(positions: np.ndarray, red: int, name: str) -> pyrender.Mesh:
    colours = np.zeros((len(positions), 3))
    colours[:, 0] = red / 255.0
    return pyrender.Mesh(
        primitives=[pyrender.Primitive(positions=positions, color_0=_with_alpha(colours), material=_unlit_material())],
        name=name,
    )


def marking_triangles(environment: Environment) -> np.ndarray:
    """(T*3, 3) m: the chevrons that mark +x on ``environment``'s surface, along the line the robot starts on
    (``MARKING_SPACING_M`` apart over the terrain's length), as triangles lifted just above the surface."""
    bounds = environment.mesh().bounds
    start_y = environment.start_xy_m[1]
    tips = np.arange(bounds[0, 0] + MARKING_DEPTH_M, bounds[1, 0], MARKING_SPACING_M)
    triangles = []
    for tip in tips:
        for side in (-1.0, 1.0):  # the two arms: from the outer end (behind the tip, to one side) to the tip
            end = np.array([tip - MARKING_DEPTH_M, start_y + side * MARKING_HALF_WIDTH_M])
            point = np.array([tip, start_y])
            along = (point - end) / np.linalg.norm(point - end)
            across = np.array([-along[1], along[0]]) * MARKING_THICKNESS_M / 2
            a, b, c, d = end - across, end + across, point + across, point - across
            triangles += [a, b, c, a, c, d, a, c, b, a, d, c]  # both windings: seen from either side
    xy = np.asarray(triangles)
    z = environment.height_at(xy[:, 0], xy[:, 1]) + MARKING_LIFT_M
    return np.column_stack([xy, z])


@functools.cache
def _marking_mesh(environment: Environment, pid: int) -> pyrender.Mesh:
    positions = marking_triangles(environment)
    colours = np.tile(np.asarray(MARKING_SRGB, dtype=float) / 255.0, (len(positions), 1))
    primitive = pyrender.Primitive(positions=positions, color_0=_with_alpha(colours), material=_unlit_material())
    return pyrender.Mesh(primitives=[primitive], name=f"marking:{environment.name}")


@functools.cache
def _marking_silhouette(environment: Environment, pid: int) -> pyrender.Mesh:
    return _flat_mesh(marking_triangles(environment), _MARKING_RED, f"marking-ids:{environment.name}")


class RobotScene:
    """A robot on its environment and a camera; pose parts and camera, then render.

    The robot is one mesh, its vertices worked out from the part poses at each
    ``set_part_transforms``: one draw call rather than one per part, each of
    which costs pyrender about 1 ms of Python, while uploading a few hundred
    vertices costs well under that. The mesh is made once; later poses
    overwrite its vertex buffer in place when it is next drawn.
    """

    def __init__(
        self,
        morphology: Morphology,
        environment: Environment,
        *,
        width: int,
        height: int,
        supersample: int = SUPERSAMPLE,
    ) -> None:
        if not 1 <= supersample <= 8:
            raise RenderError(f"supersample must be 1-8, got {supersample}")
        check_size(width, height, MAX_SIZE_PX // supersample)
        self.morphology = morphology
        self.width, self.height = width, height
        self.supersample = supersample
        self.scene = pyrender.Scene(bg_color=(*(np.asarray(SKY_SRGB) / 255.0), 1.0))
        self.scene.add(environment_mesh(environment))
        self.scene.add(_marking_mesh(environment, os.getpid()))
        boxes = part_boxes(morphology)
        # Unshared vertices, three per triangle, so every face keeps its own normal and shade.
        self._local_positions = np.stack([box.vertices[box.faces].reshape(-1, 3) for box in boxes])
        self._local_normals = np.stack([np.repeat(box.face_normals, 3, axis=0) for box in boxes])
        self._vertices_per_part = self._local_positions.shape[1]
        self.set_highlight(())
        self._robot_material = _unlit_material()
        self._robot_node: pyrender.Node | None = None
        # Primitives whose vertices changed since they were last drawn (kept here, not marked on pyrender's objects).
        self._stale: set[pyrender.Primitive] = set()
        camera = pyrender.PerspectiveCamera(
            yfov=math.radians(FIELD_OF_VIEW_DEG), aspectRatio=width / height, znear=0.01, zfar=50.0
        )
        self.camera_node = self.scene.add(camera)
        # Which part each pixel shows (for a click on the picture): the same geometry, flat, a colour per part.
        self._id_scene = pyrender.Scene(bg_color=(0.0, 0.0, 0.0, 1.0))
        self._id_scene.add(_environment_silhouette(environment, os.getpid()))
        self._id_scene.add(_marking_silhouette(environment, os.getpid()))
        self._id_camera_node = self._id_scene.add(camera)
        ids = (np.arange(len(morphology.parts)) + 1) / 255.0  # red channel = part index + 1; 0 is no part
        self._id_colours = np.repeat(np.column_stack([ids, np.zeros((len(ids), 2))]), self._vertices_per_part, axis=0)
        self._id_node: pyrender.Node | None = None
        self._world_positions: np.ndarray | None = None

    def set_highlight(self, parts: Collection[int]) -> None:
        """Draw the parts with these indices in the highlight colour (from the next ``set_part_transforms``)."""
        part_rgb = np.asarray(part_colours_srgb(self.morphology, highlight=parts), dtype=float) / 255.0
        self._vertex_colours = np.repeat(part_rgb, self._vertices_per_part, axis=0)

    def set_part_transforms(self, transforms: np.ndarray) -> None:
        """Place every part: ``transforms`` (P, 4, 4), world frame, metres."""
        transforms = np.asarray(transforms, dtype=float)
        if transforms.shape != (len(self.morphology.parts), 4, 4):
            raise RenderError(f"expected {len(self.morphology.parts)} part transforms, got shape {transforms.shape}")
        rotations, translations = transforms[:, :3, :3], transforms[:, :3, 3]
        positions = (np.einsum("pij,pvj->pvi", rotations, self._local_positions) + translations[:, None, :]).reshape(
            -1, 3
        )
        normals = np.einsum("pij,pvj->pvi", rotations, self._local_normals).reshape(-1, 3)
        colours = _with_alpha(self._vertex_colours * shade(normals)[:, None])
        self._world_positions = positions
        if self._robot_node is None:
            primitive = pyrender.Primitive(positions=positions, color_0=colours, material=self._robot_material)
            self._robot_node = self.scene.add(pyrender.Mesh(primitives=[primitive], name="robot"))
        else:
            self._replace_vertices(self._robot_node.mesh.primitives[0], positions, colours)
        if self._id_node is not None:
            self._replace_vertices(self._id_node.mesh.primitives[0], positions, None)

    def show_robot(self, visible: bool) -> None:
        """Hide or show the robot (a picture of the terrain alone tells which pixels are the robot's)."""
        if self._robot_node is not None:
            self._robot_node.mesh.is_visible = visible

    def aim_camera(self, target: np.ndarray, distance_m: float, azimuth_deg: float, elevation_deg: float) -> None:
        target = np.asarray(target, dtype=float)
        eye = target + distance_m * view_direction(azimuth_deg, elevation_deg)
        pose = look_at_pose(eye, target)
        self.scene.set_pose(self.camera_node, pose)
        self._id_scene.set_pose(self._id_camera_node, pose)

    def project(self, points: np.ndarray) -> np.ndarray:
        """(N, 2) pixel (column, row) of world ``points`` (N, 3) in the current view (row 0 at the top)."""
        camera = self.camera_node.camera
        view = np.linalg.inv(self.scene.get_pose(self.camera_node))
        projection = camera.get_projection_matrix(self.width, self.height)
        homogeneous = np.column_stack([points, np.ones(len(points))]) @ (projection @ view).T
        ndc = homogeneous[:, :2] / homogeneous[:, 3:4]
        return np.column_stack([(ndc[:, 0] + 1) / 2 * self.width, (1 - ndc[:, 1]) / 2 * self.height])

    def render(self) -> np.ndarray:
        """(height, width, 3) uint8 RGB, drawn at ``supersample`` times the size in the shared context, averaged."""
        factor = self.supersample
        big = offscreen_context().render(
            self.scene, self.width * factor, self.height * factor, int(RenderFlags.FLAT), before=self._upload
        )
        if factor == 1:
            return big
        # Pillow's box reduction: the exact rounded mean of each block, several times faster than numpy here.
        return np.asarray(Image.fromarray(big).reduce(factor))

    def render_part_ids(
        self, width: int | None = None, height: int | None = None, *, ground: bool = False
    ) -> np.ndarray:
        """(height, width) int: the index into ``morphology.parts`` that each pixel shows, -1 for none.

        Drawn at one sample a pixel (default: this scene's size; the aspect ratio
        should be this scene's), flat, one exact colour per part, so nothing blends.
        ``ground``: the terrain is ``GROUND_ID`` and the marking of +x ``MARKING_ID`` (else both are -1, as the sky).
        """
        if self._world_positions is None:
            raise RenderError("place the parts (set_part_transforms) before asking which part a pixel shows")
        if self._id_node is None:
            primitive = pyrender.Primitive(
                positions=self._world_positions, color_0=_with_alpha(self._id_colours), material=self._robot_material
            )
            self._id_node = self._id_scene.add(pyrender.Mesh(primitives=[primitive], name="robot-ids"))
        width, height = width or self.width, height or self.height
        image = offscreen_context().render(self._id_scene, width, height, int(RenderFlags.FLAT), before=self._upload)
        red = image[..., 0].astype(int)
        ids = red - 1
        ids[red == _GROUND_RED] = GROUND_ID if ground else NO_PART_ID
        ids[red == _MARKING_RED] = MARKING_ID if ground else NO_PART_ID
        ids[red == 0] = NO_PART_ID
        return ids

    def _replace_vertices(
        self, primitive: pyrender.Primitive, positions: np.ndarray, colours: np.ndarray | None
    ) -> None:
        """New vertex data for a primitive of the same size; sent to its GL buffer by ``_upload`` before a draw.

        The robot moves every frame: rebuilding its mesh made pyrender create and
        delete a vertex array and its buffers in the context each frame (about
        1 ms of Python a frame at a terminal's size).
        """
        primitive.positions = positions
        if colours is not None:
            primitive.color_0 = colours
        self._stale.add(primitive)

    def _upload(self) -> None:
        """With the context current: send the moved robot's vertices to the buffers it already has there."""
        stale, self._stale = self._stale, set()
        for primitive in stale:
            _upload_vertices(primitive)


def _upload_vertices(primitive: pyrender.Primitive) -> None:
    """Overwrite the vertex buffer pyrender made for ``primitive`` (positions then RGBA, as pyrender lays them out).

    A primitive not in the context (never drawn, or dropped by pyrender while
    another scene was drawn) is uploaded whole by pyrender from its current data.
    ``_vaid`` and ``_buffers`` are pyrender's private record of what it made in
    the context (it has no public one): tests/render/test_pyrender_private.py pins them.
    """
    if primitive._vaid is None or not primitive._buffers:
        return
    from OpenGL.GL import GL_ARRAY_BUFFER, glBindBuffer, glBufferSubData

    data = np.ascontiguousarray(np.hstack([primitive.positions, primitive.color_0]), dtype=np.float32)
    glBindBuffer(GL_ARRAY_BUFFER, primitive._buffers[0])
    glBufferSubData(GL_ARRAY_BUFFER, 0, data.nbytes, data)
    glBindBuffer(GL_ARRAY_BUFFER, 0)
