"""Terrain geometry: the study's own shapes, one source for the simulator and the renderer, safe loading."""

import math
import os
import stat
import tempfile

import numpy as np
import pytest

from evorobogami.sim import world
from evorobogami.sim.design import neutral_design
from evorobogami.sim.environments import ENVIRONMENT_NAMES, VARIANT_NAMES, SurfaceKind, _read_surface, load_environment
from evorobogami.sim.errors import SimError, SimulationError, UnknownEnvironmentError
from evorobogami.sim.simulation import simulate


def _surface_from_above(mesh, xs, ys):
    """Height of the highest face of ``mesh`` above each (x, y) (-inf where there is none)."""
    triangles = mesh.vertices[mesh.faces]
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    denominator = (b[:, 1] - c[:, 1]) * (a[:, 0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (a[:, 1] - c[:, 1])
    usable = np.abs(denominator) > 1e-12  # faces seen edge-on from above have no area there
    a, b, c, denominator = a[usable], b[usable], c[usable], denominator[usable]
    heights = np.full(len(xs), -np.inf)
    for index, (x, y) in enumerate(zip(xs, ys, strict=True)):
        u = ((b[:, 1] - c[:, 1]) * (x - c[:, 0]) + (c[:, 0] - b[:, 0]) * (y - c[:, 1])) / denominator
        v = ((c[:, 1] - a[:, 1]) * (x - c[:, 0]) + (a[:, 0] - c[:, 0]) * (y - c[:, 1])) / denominator
        w = 1.0 - u - v
        inside = (u >= -1e-9) & (v >= -1e-9) & (w >= -1e-9)
        if inside.any():
            z = u * a[:, 2] + v * b[:, 2] + w * c[:, 2]
            heights[index] = z[inside].max()
    return heights


@pytest.mark.parametrize("name", ENVIRONMENT_NAMES + VARIANT_NAMES)
def test_the_drawn_solid_is_closed_and_its_top_is_the_surface_the_simulator_uses(name):
    env = load_environment(name)
    mesh = env.mesh()
    assert mesh.is_watertight
    (x0, y0, _), (x1, y1, _) = mesh.bounds
    assert x1 - x0 == pytest.approx(env.length_m, abs=1e-6)
    # The Valley's slope slab leans 1.5 cm out under its top edge (see valley.toml).
    assert env.width_m - 1e-6 <= y1 - y0 <= env.width_m + 0.016
    rng = np.random.default_rng(7)
    inner_x = rng.uniform(x0 + 0.01, x1 - 0.01, 400)
    inner_y = rng.uniform(y0 + 0.01, min(y1, y0 + env.width_m) - 0.01, 400)
    expected = env.height_at(inner_x, inner_y)
    # Planes: 5 um (height_at moves a vertical wall's foot 1 um along, tilting the slope
    # next to it). A smooth sine's mesh is its chords, 32 a wavelength: 0.2 mm.
    tolerance = 2e-4 if env.kind.startswith("sine") else 5e-6
    assert _surface_from_above(mesh, inner_x, inner_y) == pytest.approx(expected, abs=tolerance)


@pytest.mark.parametrize(("table", "message"), [
    ({"kind": "spiral"}, "surface field 'kind': 'spiral' is not one of flat, sine_x, sine_y, profile_y, polyline"),
    ({"kind": "sine_x", "amplitude_m": 0.1, "wavelength_m": 0},
     "surface field 'wavelength_m': 0 is not a number above 0"),
    ({"kind": "sine_y", "wavelength_m": 0.3}, "surface field 'amplitude_m': missing"),
    ({"kind": "profile_y", "points_m": [[0, 0], [1, True]]},
     "surface field 'points_m': .* is not a list of \\[along, z\\]"),
    ({"kind": "polyline", "points_m": [[-0.5, 0.0], [0.5, 0.0]], "slab_thickness_m": 0.01},
     "surface field 'bottom_m': missing"),
])
def test_an_environment_files_bad_surface_is_named_in_one_line(table, message):
    with pytest.raises(UnknownEnvironmentError, match=f"^bad.toml: {message}"):
        _read_surface("bad.toml", table, 1.0, 1.0)
    good = _read_surface("good.toml", {"kind": "sine_x", "amplitude_m": 0.1, "wavelength_m": 0.4}, 1.0, 1.0)
    assert (good.kind, good.wavelength_m, good.samples_per_wavelength) == (SurfaceKind.SINE_X, 0.4, 32)


def test_the_sine_is_the_studys_coarse_irregular_polyline():
    sine = load_environment("sine")
    points = np.asarray(sine.surface.points_m)
    assert len(points) == 53 and np.diff(points[:, 0]).max() < 0.115
    assert points[:, 1].min() == pytest.approx(-0.0123, abs=1e-4)
    assert points[:, 1].max() == pytest.approx(0.0184, abs=1e-4)
    assert (sine.length_m, sine.width_m) == pytest.approx((3.77, 1.2), abs=1e-3)
    # Ridge tops (sample maxima) 41-46 cm apart, and nothing varies across the path.
    peaks = points[1:-1][(points[1:-1, 1] > points[:-2, 1]) & (points[1:-1, 1] > points[2:, 1])]
    spacing = np.diff(peaks[:, 0])
    assert spacing.min() > 0.40 and spacing.max() < 0.46
    assert np.ptp(sine.height_at(0.1, np.linspace(-0.5, 0.5, 50))) == 0


def test_the_valley_is_26_cm_wide_with_a_shoulder_on_the_wall_side_only():
    valley = load_environment("valley")
    assert valley.width_m == pytest.approx(0.26)
    assert valley.height_at(0, -0.13) == pytest.approx(0.125)  # the 6 cm shoulder
    assert valley.height_at(0, -0.1) == pytest.approx(0.125)
    assert valley.height_at(0, -0.1 + 2e-6) == pytest.approx(-0.105, abs=1e-5)
    slope = np.degrees(np.arctan((valley.height_at(0, 0.05) - valley.height_at(0, -0.05)) / 0.1))
    assert 48 < slope < 50
    # Nothing beyond the top of the slope: a ray down at y = 12 cm meets no terrain.
    assert _surface_from_above(valley.mesh(), np.array([0.0]), np.array([0.12]))[0] == -np.inf
    assert valley.boxes() is not None and load_environment("valley-wide").boxes() is None


def test_a_robot_beyond_the_top_of_the_valley_slope_falls_off_but_on_the_shoulder_it_does_not():
    import dataclasses

    valley = load_environment("valley")
    beyond = simulate(neutral_design(), dataclasses.replace(valley, start_xy_m=(0.0, 0.2)), duration_s=2.0)
    assert beyond.fell_off
    wide = load_environment("valley-wide")
    on_shoulder = simulate(neutral_design(), dataclasses.replace(wide, start_xy_m=(0.0, 0.2)), duration_s=2.0)
    assert not on_shoulder.fell_off


def test_mesh_terrains_leave_nothing_in_the_temp_folder_and_ignore_planted_files(tmp_path, monkeypatch):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    planted = tmp_path / "evorobogami-terrain"
    planted.mkdir()
    (planted / "practice-0000000000000000.stl").write_bytes(b"solid hostile\nendsolid hostile\n")
    world._terrain_mesh_shape.cache_clear()
    made = []
    real_mkdtemp = tempfile.mkdtemp

    def recording_mkdtemp(*args, **kwargs):
        folder = real_mkdtemp(*args, **kwargs)
        made.append((folder, stat.S_IMODE(os.stat(folder).st_mode)))
        return folder

    monkeypatch.setattr(tempfile, "mkdtemp", recording_mkdtemp)
    try:
        result = simulate(neutral_design(), "practice", duration_s=0.5)
    finally:
        world._terrain_mesh_shape.cache_clear()
    assert math.isfinite(result.fitness)
    assert [mode for _, mode in made] == [0o700]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["evorobogami-terrain"]  # its own folder is gone


def test_a_mesh_dart_cannot_load_is_a_simulation_error(monkeypatch):
    practice = load_environment("practice")

    class Garbage:
        def export(self, file_type):
            return b"\x00 not a mesh"

    monkeypatch.setattr(type(practice), "mesh", lambda self: Garbage())
    world._terrain_mesh_shape.cache_clear()
    try:
        with pytest.raises(SimulationError, match="could not load the practice terrain") as caught:
            world.build_terrain(practice)
    finally:
        world._terrain_mesh_shape.cache_clear()
    assert isinstance(caught.value, SimError)
