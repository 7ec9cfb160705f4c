"""Environments: their geometry is data (``data/environments/*.toml``), read here only.

The simulator collides with ``Environment.mesh()`` (or a box for flat ground,
which is the same shape) and the renderer draws the same mesh, so what is drawn
is what was simulated. Axes: +x forward, +y left, +z up; metres. Each platform is
centred on the origin, ``length_m`` along x and ``width_m`` along y, with edges
a robot can fall off.
"""

from __future__ import annotations

import functools
import math
import tomllib
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import trimesh
from evorobogami.sim.errors import UnknownEnvironmentError

from evorobogami import data_file

DATA_DIR = data_file("environments")
ENVIRONMENT_NAMES = ("ground", "sine", "valley", "practice")
TASK_ENVIRONMENTS = ("ground", "sine", "valley")
SURFACE_KINDS = ("flat", "sine_x", "sine_y", "profile_y")
# Depth of the solid block under the surface: deep enough that nothing tunnels through.
BLOCK_DEPTH_M = 0.2
WALL_STEP_M = 1e-6


@dataclass(frozen=True)
class Environment:
    name: str
    title: str
    description: str
    length_m: float
    width_m: float
    start_xy_m: tuple[float, float]
    surface: dict[str, Any] = field(hash=False, compare=False)

    @property
    def kind(self) -> str:
        return str(self.surface["kind"])

    def height_at(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Surface height (m) at points (x, y); for a vertical wall, the top of the wall."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        kind = self.kind
        if kind == "flat":
            return np.zeros(np.broadcast(x, y).shape)
        if kind in ("sine_x", "sine_y"):
            along = x if kind == "sine_x" else y
            amplitude = float(self.surface["amplitude_m"])
            wavelength = float(self.surface["wavelength_m"])
            heights = amplitude * np.sin(2.0 * math.pi * along / wavelength)
            return np.broadcast_to(heights, np.broadcast(x, y).shape).copy()
        points = self._profile_points()
        heights = np.interp(y, points[:, 0], points[:, 1])
        return np.broadcast_to(heights, np.broadcast(x, y).shape).copy()

    def _profile_points(self) -> np.ndarray:
        """The (y, z) profile, with the foot of each vertical wall moved 1 um towards +y.

        A wall is then a very steep slope: a heightfield, and a solid whose
        vertices stay distinct (so its mesh is watertight).
        """
        points = np.asarray(self.surface["points_m"], dtype=float).copy()
        for index in range(1, len(points)):
            if points[index, 0] <= points[index - 1, 0]:
                points[index, 0] = points[index - 1, 0] + WALL_STEP_M
        return points

    @property
    def lowest_surface_m(self) -> float:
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
        xs = np.array([-half_l, half_l])
        ys = np.array([-half_w, half_w])
        if kind in ("sine_x", "sine_y"):
            per = int(self.surface.get("samples_per_wavelength", 32))
            span = self.length_m if kind == "sine_x" else self.width_m
            count = max(2, math.ceil(span / float(self.surface["wavelength_m"]) * per) + 1)
            if kind == "sine_x":
                xs = np.linspace(-half_l, half_l, count)
            else:
                ys = np.linspace(-half_w, half_w, count)
        grid_x, grid_y = np.meshgrid(xs, ys, indexing="ij")
        return xs, ys, self.height_at(grid_x, grid_y)

    def mesh(self) -> trimesh.Trimesh:
        """The platform as a closed solid (top surface, four walls, flat bottom)."""
        return _platform_mesh(self)


@functools.cache
def _platform_mesh(env: Environment) -> trimesh.Trimesh:
    xs, ys, heights = env._surface_grid()
    nx, ny = heights.shape
    bottom = float(heights.min()) - BLOCK_DEPTH_M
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
    if name not in ENVIRONMENT_NAMES:
        raise UnknownEnvironmentError(f"unknown environment '{name}' (allowed: {', '.join(ENVIRONMENT_NAMES)})")
    path = DATA_DIR / f"{name}.toml"
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise UnknownEnvironmentError(f"environment file {path}: {exc}") from exc
    try:
        surface = dict(data["surface"])
        if surface.get("kind") not in SURFACE_KINDS:
            raise UnknownEnvironmentError(f"{path}: surface.kind must be one of {', '.join(SURFACE_KINDS)}")
        start = data["start_xy_m"]
        return Environment(
            name=str(data["name"]),
            title=str(data["title"]),
            description=str(data["description"]),
            length_m=float(data["length_m"]),
            width_m=float(data["width_m"]),
            start_xy_m=(float(start[0]), float(start[1])),
            surface=surface,
        )
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise UnknownEnvironmentError(f"{path}: missing or malformed key {exc}") from exc
