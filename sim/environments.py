"""Environments: their geometry is data (``data/environments/*.toml``), read here only.

Two representations, one per environment, and one source for the simulator and
the renderer: a terrain made of planes (flat ground, the study's Sine polyline,
the Valley) is a set of boxes (``Environment.boxes()``), which the simulator
collides with as boxes (ODE's box-box test is far cheaper than its trimesh
test) and ``Environment.mesh()`` gives the renderer as the same boxes' faces; a
smooth terrain (Practice, the old shapes ``sine-smooth`` and ``valley-wide``)
has no boxes and is collided with as ``Environment.mesh()`` itself. So what is
drawn is what was simulated. Axes: +x forward, +y left, +z up; metres. A
platform is centred on the origin along the axis it is not profiled along;
along a profile's axis it spans the profile's points. It has edges a robot
can fall off.
"""

from __future__ import annotations

import functools
import itertools
import math
import tomllib
from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING

import numpy as np

from evorobogami import data_file
from evorobogami.fields import Fields, FieldTypeError, list_of, number
from evorobogami.sim.errors import UnknownEnvironmentError

if TYPE_CHECKING:
    import trimesh

DATA_DIR = data_file("environments")
ENVIRONMENT_NAMES = ("ground", "sine", "valley", "practice")
TASK_ENVIRONMENTS = ("ground", "sine", "valley")
# Earlier shapes, kept selectable by name (benchmarks, comparisons); not the study's.
VARIANT_NAMES = ("sine-smooth", "valley-wide")
# Depth of the solid block under the surface: deep enough that nothing tunnels through.
BLOCK_DEPTH_M = 0.2
WALL_STEP_M = 1e-6
# A polyline's base block stops this far below its lowest point, so that a foot at
# the bottom of a dip touches the slabs only, not a third box as well.
BASE_GAP_M = 0.005


class SurfaceKind(StrEnum):
    """The shape of a terrain's top surface; the value is what an environment file's ``surface.kind`` holds."""

    FLAT = "flat"
    SINE_X = "sine_x"  # a sine whose ridges cross the x axis
    SINE_Y = "sine_y"
    PROFILE_Y = "profile_y"  # an (y, z) profile, smooth (collided as its mesh)
    POLYLINE = "polyline"  # an (along, z) profile of straight segments, collided as boxes (or as its mesh)


SURFACE_KINDS = tuple(kind.value for kind in SurfaceKind)


@dataclass(frozen=True)
class Surface:
    """An environment file's ``[surface]`` table, read and checked once (``load_environment``)."""

    kind: SurfaceKind
    amplitude_m: float = 0.0  # the sines
    wavelength_m: float = 0.0  # the sines
    samples_per_wavelength: int = 32  # the sines: the smooth mesh's resolution
    points_m: tuple[tuple[float, float], ...] = ()  # profile_y, polyline: (along, z) pairs in order
    axis: str = "y"  # polyline: the axis the profile runs along, "x" or "y"
    collide_as: str = "boxes"  # polyline: "boxes" or "mesh"
    bottom_m: float | None = None  # the solid's bottom (None: BLOCK_DEPTH_M below the lowest point)
    slab_thickness_m: float = 0.0  # polyline: the slab under each sloped segment


@dataclass(frozen=True)
class TerrainBox:
    """One box of a terrain: full side lengths (m) and its pose in the world (4x4)."""

    size_m: tuple[float, float, float]
    transform: np.ndarray = field(hash=False, compare=False)


@dataclass(frozen=True)
class Environment:
    name: str
    title: str
    description: str
    length_m: float
    width_m: float
    start_xy_m: tuple[float, float]
    surface: Surface = field(hash=False, compare=False)

    @property
    def kind(self) -> SurfaceKind:
        return self.surface.kind

    @property
    def profile_axis(self) -> str:
        """The axis a profile runs along: "x" (Sine's ridges cross the path) or "y" (the Valley's section)."""
        return self.surface.axis

    def height_at(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Surface height (m) at points (x, y); for a vertical wall, the top of the wall."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        kind = self.kind
        if kind == "flat":
            return np.zeros(np.broadcast(x, y).shape)
        if kind in ("sine_x", "sine_y"):
            along = x if kind == "sine_x" else y
            surface = self.surface
            heights = surface.amplitude_m * np.sin(2.0 * math.pi * along / surface.wavelength_m)
            return np.broadcast_to(heights, np.broadcast(x, y).shape).copy()
        points = self._profile_points()
        along = x if kind == "polyline" and self.profile_axis == "x" else y
        heights = np.interp(along, points[:, 0], points[:, 1])
        return np.broadcast_to(heights, np.broadcast(x, y).shape).copy()

    def _profile_points(self) -> np.ndarray:
        """The (along, z) profile, with the foot of each vertical wall moved 1 um further along.

        A wall is then a very steep slope: a heightfield, and a solid whose
        vertices stay distinct (so its mesh is watertight).
        """
        points = np.asarray(self.surface.points_m, dtype=float).copy()
        for index in range(1, len(points)):
            if points[index, 0] <= points[index - 1, 0]:
                points[index, 0] = points[index - 1, 0] + WALL_STEP_M
        return points

    @property
    def lowest_surface_m(self) -> float:
        if self.kind == "polyline":
            return min(z for _along, z in self.surface.points_m)
        return float(self._surface_grid()[2].min())

    def _surface_grid(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sample points of the top surface: xs (nx,), ys (ny,), heights (nx, ny)."""
        half_l, half_w = self.length_m / 2, self.width_m / 2
        kind = self.kind
        if kind == "profile_y":
            points = self._profile_points()
            ys = np.clip(points[:, 0], -half_w, half_w)
            xs = np.array([-half_l, half_l])
            return xs, ys, np.tile(points[:, 1], (2, 1))
        if kind == "polyline":
            points = self._profile_points()
            if self.profile_axis == "x":
                return points[:, 0], np.array([-half_w, half_w]), np.tile(points[:, 1][:, None], (1, 2))
            return np.array([-half_l, half_l]), points[:, 0], np.tile(points[:, 1], (2, 1))
        xs = np.array([-half_l, half_l])
        ys = np.array([-half_w, half_w])
        if kind in ("sine_x", "sine_y"):
            per = self.surface.samples_per_wavelength
            span = self.length_m if kind == "sine_x" else self.width_m
            count = max(2, math.ceil(span / self.surface.wavelength_m * per) + 1)
            if kind == "sine_x":
                xs = np.linspace(-half_l, half_l, count)
            else:
                ys = np.linspace(-half_w, half_w, count)
        grid_x, grid_y = np.meshgrid(xs, ys, indexing="ij")
        return xs, ys, self.height_at(grid_x, grid_y)

    def boxes(self) -> tuple[TerrainBox, ...] | None:
        """The terrain as boxes, for a terrain made of planes; None for a smooth one (collided as its mesh)."""
        if self.kind == "flat":
            size = (self.length_m, self.width_m, BLOCK_DEPTH_M)
            return (TerrainBox(size, _pose(0.0, (0.0, 0.0, -BLOCK_DEPTH_M / 2))),)
        if self.kind == "polyline" and self.surface.collide_as == "boxes":
            return _polyline_boxes(self)
        return None

    def mesh(self) -> trimesh.Trimesh:
        """The solid the simulator collides with: its boxes' faces, or the closed solid of a smooth surface."""
        return _platform_mesh(self)


def _pose(pitch_or_roll: float, centre: tuple[float, float, float], axis: str = "x") -> np.ndarray:
    """A 4x4 pose: a rotation about y (for a profile along x) or about x (along y), then ``centre``."""
    transform = np.eye(4)
    c, s = math.cos(pitch_or_roll), math.sin(pitch_or_roll)
    if axis == "x":  # rotate about y so that +x rises by the angle
        transform[:3, :3] = [[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]]
    else:  # rotate about x so that +y rises by the angle
        transform[:3, :3] = [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
    transform[:3, 3] = centre
    return transform


@functools.cache
def _polyline_boxes(environment: Environment) -> tuple[TerrainBox, ...]:
    """A polyline's solid as boxes: one per segment, and a base block under them all.

    A level segment is a block down to the bottom; a sloped one a slab of
    ``slab_thickness_m`` under it (tilted with it, so its top face is the
    segment); a vertical one is the side of the block next to it. Seen from
    above the union's top surface is the polyline itself.
    """
    axis = environment.profile_axis
    points = np.asarray(environment.surface.points_m, dtype=float)
    bottom = environment.surface.bottom_m
    assert bottom is not None  # a polyline's reader requires it
    thickness = environment.surface.slab_thickness_m
    across = environment.width_m if axis == "x" else environment.length_m

    def box(along_size: float, height: float, angle: float, along: float, z: float) -> TerrainBox:
        size = (along_size, across, height) if axis == "x" else (across, along_size, height)
        centre = (along, 0.0, z) if axis == "x" else (0.0, along, z)
        return TerrainBox(size, _pose(angle, centre, axis))

    boxes = []
    for (a0, z0), (a1, z1) in itertools.pairwise(points):
        run, rise = a1 - a0, z1 - z0
        if abs(run) < 1e-12:
            continue
        if abs(rise) < 1e-12:
            boxes.append(box(run, z0 - bottom, 0.0, (a0 + a1) / 2, (z0 + bottom) / 2))
            continue
        angle = math.atan2(rise, run)
        # The slab's centre is half a thickness below the segment's midpoint, along the segment's normal.
        normal = np.array([-math.sin(angle), math.cos(angle)])
        centre = np.array([(a0 + a1) / 2, (z0 + z1) / 2]) - normal * thickness / 2
        boxes.append(box(math.hypot(run, rise), thickness, angle, float(centre[0]), float(centre[1])))
    base_top = float(points[:, 1].min()) - BASE_GAP_M
    start, end = float(points[0, 0]), float(points[-1, 0])
    boxes.append(box(end - start, base_top - bottom, 0.0, (start + end) / 2, (base_top + bottom) / 2))
    return tuple(boxes)


@functools.cache
def _platform_mesh(environment: Environment) -> trimesh.Trimesh:
    import trimesh  # 1-2 s to import: only where a mesh is built, not for the names (every command's options)

    boxes = environment.boxes()
    if boxes is not None:
        solid = trimesh.util.concatenate(
            [trimesh.creation.box(extents=b.size_m, transform=b.transform) for b in boxes]
        )
        assert isinstance(solid, trimesh.Trimesh)  # concatenating meshes gives a mesh (typed as any geometry)
        return solid
    xs, ys, heights = environment._surface_grid()
    nx, ny = int(heights.shape[0]), int(heights.shape[1])
    surface = environment.surface
    bottom = surface.bottom_m if surface.bottom_m is not None else float(heights.min()) - BLOCK_DEPTH_M
    grid_x, grid_y = np.meshgrid(xs, ys, indexing="ij")
    top = np.column_stack([grid_x.ravel(), grid_y.ravel(), heights.ravel()])
    low = np.column_stack([grid_x.ravel(), grid_y.ravel(), np.full(nx * ny, bottom)])
    vertices = np.vstack([top, low])
    offset = nx * ny

    def index(i: int, j: int) -> int:
        return i * ny + j

    faces: list[tuple[int, int, int]] = []
    for i in range(nx - 1):
        for j in range(ny - 1):
            a, b, c, d = index(i, j), index(i + 1, j), index(i + 1, j + 1), index(i, j + 1)
            faces += [(a, b, c), (a, c, d)]  # top, normal +z
            faces += [(a + offset, c + offset, b + offset), (a + offset, d + offset, c + offset)]
    # Side walls: walk the boundary of the grid counter-clockwise seen from above.
    ring = (
        [index(i, 0) for i in range(nx)]
        + [index(nx - 1, j) for j in range(1, ny)]
        + [index(i, ny - 1) for i in range(nx - 2, -1, -1)]
        + [index(0, j) for j in range(ny - 2, 0, -1)]
    )
    for k, a in enumerate(ring):
        b = ring[(k + 1) % len(ring)]
        faces += [(a, a + offset, b), (b, a + offset, b + offset)]
    mesh = trimesh.Trimesh(vertices=vertices, faces=np.asarray(faces), process=True)
    mesh.fix_normals()
    return mesh


@functools.cache
def load_environment(name: str) -> Environment:
    """Load an environment by name (one of ENVIRONMENT_NAMES) from data/environments."""
    if name not in ENVIRONMENT_NAMES + VARIANT_NAMES:
        allowed = ", ".join(ENVIRONMENT_NAMES + VARIANT_NAMES)
        raise UnknownEnvironmentError(f"unknown environment '{name}' (allowed: {allowed})")
    path = DATA_DIR / f"{name}.toml"
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise UnknownEnvironmentError(f"environment file {path}: {exc}") from exc
    try:
        start = data["start_xy_m"]
        length_m, width_m = float(data["length_m"]), float(data["width_m"])
        name, title, description = str(data["name"]), str(data["title"]), str(data["description"])
        start_xy_m = (float(start[0]), float(start[1]))
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise UnknownEnvironmentError(f"{path}: missing or malformed key {exc}") from exc
    return Environment(name=name, title=title, description=description, length_m=length_m, width_m=width_m,
                       start_xy_m=start_xy_m, surface=_read_surface(path, data.get("surface"), length_m, width_m))


def _read_surface(path: object, table: object, length_m: float, width_m: float) -> Surface:
    """The ``[surface]`` table as a Surface: the fields its kind needs, each checked (one line naming it)."""
    if not isinstance(table, dict):
        raise UnknownEnvironmentError(f"{path}: missing or malformed key 'surface'")
    f = Fields(table, lambda line: UnknownEnvironmentError(f"{path}: {line}"), label="surface field")
    kind = f.member("kind", SurfaceKind)
    bottom = f.number("bottom_m") if f.has("bottom_m") else None
    if kind in (SurfaceKind.SINE_X, SurfaceKind.SINE_Y):
        samples = f.whole("samples_per_wavelength", minimum=1) if f.has("samples_per_wavelength") else 32
        return Surface(kind=kind, amplitude_m=f.number("amplitude_m"), wavelength_m=f.read("wavelength_m", _positive),
                       samples_per_wavelength=samples, bottom_m=bottom)
    if kind is SurfaceKind.FLAT:
        return Surface(kind=kind, bottom_m=bottom)
    points = f.read("points_m", _profile)
    if kind is SurfaceKind.PROFILE_Y:
        return Surface(kind=kind, points_m=points, bottom_m=bottom)
    surface = Surface(kind=kind, points_m=points, axis=f.text("axis") if f.has("axis") else "y",
                      collide_as=f.text("collide_as") if f.has("collide_as") else "boxes",
                      bottom_m=f.number("bottom_m"), slab_thickness_m=f.number("slab_thickness_m"))  # both required
    _check_polyline(path, surface, length_m, width_m)
    return surface


def _positive(value: object) -> float:
    parsed = number(value)
    if not parsed > 0:
        raise FieldTypeError(value, "a number above 0")
    return parsed


def _profile(value: object) -> tuple[tuple[float, float], ...]:
    """[[along, z], ...] as pairs of floats."""

    def pair(item: object) -> tuple[float, float]:
        values = list_of(item, number)
        if len(values) != 2:
            raise FieldTypeError(item, "an [along, z] pair")
        return values[0], values[1]

    return list_of(value, pair, what="a list of [along, z] pairs")


def _check_polyline(path: object, surface: Surface, length_m: float, width_m: float) -> None:
    if surface.axis not in ("x", "y") or surface.collide_as not in ("boxes", "mesh"):
        raise UnknownEnvironmentError(f"{path}: surface.axis must be x or y, surface.collide_as boxes or mesh")
    points = np.asarray(surface.points_m, dtype=float)
    if len(points) < 2 or np.any(np.diff(points[:, 0]) < 0):
        raise UnknownEnvironmentError(f"{path}: surface.points_m must be two or more [along, z] pairs in order")
    span = points[-1, 0] - points[0, 0]
    stated = length_m if surface.axis == "x" else width_m
    if abs(span - stated) > 1e-6:
        raise UnknownEnvironmentError(f"{path}: the profile spans {span:.6f} m along {surface.axis}, the file says "
                                      f"{stated}")
    assert surface.bottom_m is not None  # read as required for a polyline
    if not surface.bottom_m < points[:, 1].min() - BASE_GAP_M or not surface.slab_thickness_m > 0:
        raise UnknownEnvironmentError(f"{path}: surface.bottom_m must lie below the profile, slab_thickness_m above 0")

