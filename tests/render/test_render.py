"""The offscreen renderer: previews, walk GIFs, mesh export, the shared context, the CLI, missing OSMesa."""

from __future__ import annotations

import dataclasses
import io
import math
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
import trimesh

from evorobogami.cli import main
from evorobogami.render import animate, animation_frames, export_mesh, frame_count, preview, preview_png_bytes
from evorobogami.render.errors import RenderError
from evorobogami.render.scene import RobotScene
from evorobogami.render.stills import preview_scene
from evorobogami.sim.design import GENOME_LENGTH, design_from_genome, load_design, neutral_design, set_allele
from evorobogami.sim.environments import ENVIRONMENT_NAMES, load_environment
from evorobogami.sim.morphology import build_morphology
from evorobogami.sim.simulation import rest_pose_transforms, simulate
from evorobogami.sim.summary import EndReason
from evorobogami.tui.cells import picture_pixels, to_glyph_grid
from evorobogami.tui.rendering import TERMINAL_SUPERSAMPLE

REPO = Path(__file__).resolve().parents[2]
NEUTRAL_JSON = REPO / "data" / "designs" / "neutral.json"
TUTORIAL_JSON = REPO / "data" / "designs" / "tutorial.json"
DESIGNS = {"neutral": neutral_design(), "tutorial": load_design(TUTORIAL_JSON)}


def red_mask(image: np.ndarray) -> np.ndarray:
    rgb = image.astype(int)
    return (rgb[..., 0] > 140) & (rgb[..., 1] < 90) & (rgb[..., 2] < 90)


def centroid(mask: np.ndarray) -> np.ndarray:
    rows, columns = np.nonzero(mask)
    return np.array([columns.mean(), rows.mean()])


@pytest.fixture(scope="module")
def short_walk():
    design = neutral_design()
    return design, simulate(design, "ground", duration_s=2.0)


@pytest.mark.parametrize("env", ENVIRONMENT_NAMES)
def test_preview_is_an_rgb_picture_with_robot_and_floor(env):
    image = preview(neutral_design(), env=env)
    assert image.shape == (240, 320, 3) and image.dtype == np.uint8
    colours = np.unique(image.reshape(-1, 3), axis=0)
    assert len(colours) > 50, "a blank or flat image"
    assert image.std() > 20


@pytest.mark.parametrize("name", sorted(DESIGNS))
def test_red_pixels_are_on_the_front_left_leg_in_the_preview(name):
    morphology = build_morphology(DESIGNS[name])
    scene = preview_scene(morphology, supersample=1)
    red = red_mask(scene.render())
    assert red.sum() > 100, "the front-left leg is not drawn red"
    # Which part each red pixel shows: the front-left leg's links.
    on_front_left = np.isin(scene.render_part_ids(), morphology.joint_parts(morphology.front_left_leg))
    assert (red & on_front_left).sum() / red.sum() > 0.95


@pytest.mark.parametrize("name", sorted(DESIGNS))
def test_red_pixels_are_front_left_seen_from_above(name):
    # Camera above the body, behind it: +x (forward) is up in the image and +y (left) is to the left.
    morphology = build_morphology(DESIGNS[name])
    env = load_environment("ground")
    transforms = rest_pose_transforms(morphology, env)
    scene = RobotScene(morphology, env, width=240, height=240)
    scene.set_part_transforms(transforms)
    scene.aim_camera(transforms[0, :3, 3], 0.6, azimuth_deg=180.0, elevation_deg=89.0)
    red = red_mask(scene.render())
    assert red.sum() > 20
    column, row = centroid(red)
    assert column < 120 and row < 120, f"red centroid at ({column:.0f}, {row:.0f}), not in the upper-left quadrant"
    assert not red[:, 120:].any(), "red pixels on the robot's right side"


def test_camera_rises_above_the_valley_slope_to_see_a_robot_down_in_the_v():
    from evorobogami.render.scene import unoccluded_elevation, view_direction

    valley, ground = load_environment("valley"), load_environment("ground")
    bottom_of_v = np.array([0.0, -0.08, float(valley.height_at(0.0, -0.08)) + 0.03])
    low = 24.0
    sight = bottom_of_v + np.linspace(0.05, 0.4, 30)[:, None] * view_direction(65.0, low)
    assert (sight[:, 2] < valley.height_at(sight[:, 0], sight[:, 1])).any(), "the slope should hide it from low down"
    raised = unoccluded_elevation(valley, bottom_of_v, 0.4, 65.0, low)
    assert raised > 40.0
    sight = bottom_of_v + np.linspace(0.05, 0.4, 30)[:, None] * view_direction(65.0, raised)
    assert (sight[:, 2] > valley.height_at(sight[:, 0], sight[:, 1])).all()
    assert unoccluded_elevation(ground, np.array([0.0, 0.0, 0.05]), 0.4, 65.0, low) == low


def test_preview_png_bytes_is_a_png_of_the_preview_and_is_deterministic():
    data = preview_png_bytes(neutral_design(), env="sine")
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert np.array_equal(iio.imread(data), preview(neutral_design(), env="sine"))
    assert preview_png_bytes(neutral_design(), env="sine") == data


def test_context_is_shared_resized_and_usable_from_worker_threads():
    from evorobogami.render.context import offscreen_context

    design = neutral_design()
    sizes = [(320, 240), (160, 120), (200, 300), (320, 240)]
    one_by_one = [preview(design, width=w, height=h) for w, h in sizes]
    assert [image.shape for image in one_by_one] == [(h, w, 3) for w, h in sizes]
    assert np.array_equal(one_by_one[0], one_by_one[-1]), "resizing the context changed the picture"
    with ThreadPoolExecutor(max_workers=3) as pool:
        concurrent = list(pool.map(lambda size: preview(design, width=size[0], height=size[1]), sizes * 2))
    assert all(np.array_equal(a, b) for a, b in zip(concurrent, one_by_one * 2, strict=True))
    assert offscreen_context() is offscreen_context()


def _sine_preview(_: int) -> np.ndarray:
    return preview(neutral_design(), env="sine")


def test_a_process_forked_after_drawing_draws_the_same_picture():
    # llvmpipe's rasteriser threads do not survive fork; render/ rasterises on the calling thread so this works.
    import multiprocessing

    parent = _sine_preview(0)
    with multiprocessing.get_context("fork").Pool(1) as pool:
        child = pool.map_async(_sine_preview, [0]).get(timeout=60)[0]
    assert np.array_equal(child, parent)


def test_gif_has_the_expected_frames_and_opens_with_imageio(short_walk):
    design, result = short_walk
    data = animate(result, design, "ground", speedup=1.0, fps=5.0)
    frames = iio.imread(data, index=None)
    expected = frame_count(float(result.trajectory.times[-1]), 1.0, 5.0)
    assert expected == 11  # 0, 0.2, ..., 2.0 s
    assert frames.shape[0] == expected and frames.shape[1:3] == (240, 320)
    assert not np.array_equal(frames[0], frames[-1]), "the robot and the caption should change over the walk"
    assert red_mask(frames[0][..., :3]).any()


def test_last_caption_gives_the_recorded_fitness_at_the_end_of_the_run(short_walk):
    from evorobogami.render.animation import frame_captions, frame_sample_indices

    _, result = short_walk
    # 2 s is not a whole number of 0.3 s frame steps: the last frame still shows the end, not 1.8 s.
    assert frame_sample_indices(result.trajectory.times, 3.0, 10.0)[-1] == len(result.trajectory.times) - 1
    assert frame_captions(result)[-1].splitlines() == ["t   2.0 s  (3x)", f"fitness {result.fitness:+.3f} m"]


def test_a_robot_that_ends_on_its_back_is_said_to_have_fallen_over(short_walk):
    from evorobogami.render.animation import frame_captions

    _, result = short_walk
    quaternions = result.trajectory.quaternions.copy()
    quaternions[-1, 0] = (0.0, 1.0, 0.0, 0.0)  # the body turned half round about x: upside down
    flipped = dataclasses.replace(result, trajectory=dataclasses.replace(result.trajectory, quaternions=quaternions))
    assert frame_captions(flipped)[-1].endswith("· the robot fell over")
    assert "fell over" not in frame_captions(result)[-1]


def test_default_gif_shows_thirty_seconds_three_times_faster():
    assert frame_count(30.0, 3.0, 10.0) == 101  # 10 s of GIF, both ends included
    assert frame_count(5.0, 3.0, 10.0) == 18  # 0 to 4.8 s, then the end


def test_animating_the_same_result_twice_gives_identical_bytes(short_walk):
    design, result = short_walk
    first = animate(result, design, "ground")
    assert animate(result, design, "ground") == first
    again = simulate(design, "ground", duration_s=2.0)
    assert animate(again, design, "ground") == first


def test_animation_frames_match_the_gif_frame_count_and_size(short_walk):
    design, result = short_walk
    frames = animation_frames(result, design, width=160, height=120)
    assert len(frames) == frame_count(2.0, 3.0, 10.0) == 8  # 0, 0.3, ... 1.8 s and the end, 2.0 s
    assert all(frame.shape == (120, 160, 3) and frame.dtype == np.uint8 for frame in frames)


def test_a_scene_moved_in_place_draws_what_a_scene_built_for_that_pose_draws(short_walk):
    # The robot's vertex buffer is overwritten in place between frames; a fresh scene per pose is the reference.
    design, result = short_walk
    morphology, env = build_morphology(design), load_environment("ground")
    moved = RobotScene(morphology, env, width=64, height=48, supersample=1)
    target = result.trajectory.positions[0, 0]
    pictures = []
    for sample in (0, len(result.trajectory.times) // 2, len(result.trajectory.times) - 1):
        transforms = result.trajectory.transforms(sample)
        fresh = RobotScene(morphology, env, width=64, height=48, supersample=1)
        for scene in (moved, fresh):
            scene.set_part_transforms(transforms)
            scene.aim_camera(target, 0.8, 65.0, 24.0)
        drawn = moved.render()
        assert np.array_equal(drawn, fresh.render())
        assert np.array_equal(moved.render_part_ids(), fresh.render_part_ids())
        pictures.append(drawn)
    assert not np.array_equal(pictures[0], pictures[-1]), "the robot moved: the frames differ"


def test_the_frames_come_one_at_a_time_and_match_the_whole_walk(short_walk):
    from evorobogami.render.animation import iter_animation_frames

    design, result = short_walk
    frames = iter_animation_frames(result, design, width=64, height=48, supersample=1, caption=False)
    first = next(frames)
    rest = list(frames)
    whole = animation_frames(result, design, width=64, height=48, supersample=1, caption=False)
    assert len(whole) == 1 + len(rest) and all(np.array_equal(a, b) for a, b in zip([first, *rest], whole, strict=True))


def test_a_failed_evaluation_is_animated_and_says_so(short_walk):
    design, result = short_walk
    failed = dataclasses.replace(
        result, reason=EndReason.UNSTABLE, fitness=math.nan, dx=math.nan, dy=math.nan
    )
    normal, broken = animation_frames(result, design), animation_frames(failed, design)
    assert len(broken) == len(normal)
    caption = (slice(0, 40), slice(0, 160))
    assert not np.array_equal(broken[0][caption], normal[0][caption])
    assert np.array_equal(broken[0][60:], normal[0][60:]), "only the caption should differ"


def test_animation_refuses_a_result_from_another_environment_or_design(short_walk):
    design, result = short_walk
    other = DESIGNS["tutorial"]
    assert len(build_morphology(other).parts) != len(build_morphology(design).parts)
    with pytest.raises(RenderError, match="simulated on 'ground'"):
        animate(result, design, "sine")
    with pytest.raises(RenderError, match="parts"):
        animate(result, other, "ground")
    with pytest.raises(RenderError, match="fps"):
        animate(result, design, "ground", fps=0)


def test_animation_refuses_a_result_without_a_recorded_trajectory():
    design = neutral_design()
    result = simulate(design, "ground", duration_s=2.0, record_trajectory=False)
    with pytest.raises(RenderError, match="record_trajectory"):
        animate(result, design, "ground")


@pytest.mark.parametrize("name", sorted(DESIGNS))
def test_glb_export_loads_back_with_one_node_per_part(tmp_path, name):
    morphology = build_morphology(DESIGNS[name])
    path = export_mesh(DESIGNS[name], tmp_path / "robot.glb")
    scene = trimesh.load(path)
    assert isinstance(scene, trimesh.Scene)
    assert sorted(scene.geometry) == sorted(part.name for part in morphology.parts)
    assert len(scene.graph.nodes_geometry) == len(morphology.parts)
    body = scene.geometry["body"]
    assert np.allclose(body.extents, morphology.parts[0].size_m)


@pytest.mark.parametrize("name", sorted(DESIGNS))
def test_stl_export_is_one_mesh_of_every_part(tmp_path, name):
    morphology = build_morphology(DESIGNS[name])
    path = export_mesh(DESIGNS[name], tmp_path / "robot.stl")
    mesh = trimesh.load(path)
    assert isinstance(mesh, trimesh.Trimesh)
    assert len(mesh.faces) == 12 * len(morphology.parts)  # a box is 12 triangles
    lowest = min(part.rest_center_m[2] - part.size_m[2] / 2 for part in morphology.parts)
    assert mesh.bounds[0][2] == pytest.approx(lowest)


def test_export_refuses_other_suffixes(tmp_path):
    with pytest.raises(RenderError, match=r"\.glb or \.stl"):
        export_mesh(neutral_design(), tmp_path / "robot.obj")


def test_cli_writes_png_and_mesh(tmp_path, capsys):
    png, glb = tmp_path / "robot.png", tmp_path / "robot.glb"
    assert main(["render", str(NEUTRAL_JSON), "--env", "valley", "--out", str(png)]) == 0
    assert iio.imread(png).shape == (240, 320, 3)
    assert main(["render", str(NEUTRAL_JSON), "--out", str(glb)]) == 0
    assert len(trimesh.load(glb).geometry) == len(build_morphology(neutral_design()).parts)
    assert "wrote" in capsys.readouterr().out


def test_cli_simulates_then_animates_a_gif(tmp_path):
    gif = tmp_path / "walk.gif"
    assert main(["render", str(NEUTRAL_JSON), "--out", str(gif), "--duration", "1.5", "--width", "160",
                 "--height", "120"]) == 0
    frames = iio.imread(gif, index=None)
    assert frames.shape[:3] == (frame_count(1.5, 3.0, 10.0), 120, 160)


@pytest.mark.parametrize(
    ("out", "message"),
    [("robot.jpg", "--out must end in"), ("missing/robot.png", "does not exist"), ("robot", "--out must end in")],
)
def test_cli_bad_output_is_one_line_and_exit_2(tmp_path, capsys, out, message):
    assert main(["render", str(NEUTRAL_JSON), "--out", str(tmp_path / out)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


def unloadable_osmesa_dir(folder: Path) -> Path:
    """A folder where every name PyOpenGL's loader tries for OSMesa is a file the dynamic loader rejects.

    PyOpenGL (3.1.10) dlopens libOSMesa.so, then libOSMesa.so.9 down to .so.0;
    with this folder first on LD_LIBRARY_PATH each attempt fails exactly as
    when the library is not installed, and PyOpenGL is left with no library.
    """
    folder.mkdir()
    for suffix in ["", *(f".{version}" for version in range(10))]:
        (folder / f"libOSMesa.so{suffix}").write_bytes(b"")
    return folder


def run_without_osmesa(tmp_path: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = {"PATH": "/usr/bin:/bin", "LD_LIBRARY_PATH": str(unloadable_osmesa_dir(tmp_path / "no-osmesa"))}
    return subprocess.run(
        [sys.executable, *args], cwd=REPO, env=env, capture_output=True, text=True, timeout=120, check=False
    )


@pytest.mark.slow
def test_missing_osmesa_is_one_line_naming_the_package_from_the_cli(tmp_path):
    completed = run_without_osmesa(
        tmp_path, "-m", "evorobogami.cli", "render", str(NEUTRAL_JSON), "--out", str(tmp_path / "robot.png")
    )
    assert completed.returncode == 2
    lines = completed.stderr.strip().splitlines()
    assert len(lines) == 1, completed.stderr
    assert "libosmesa6" in lines[0] and "apt-get install libosmesa6" in lines[0]
    assert not (tmp_path / "robot.png").exists()


@pytest.mark.slow
def test_missing_osmesa_raises_render_error_from_the_library(tmp_path):
    script = (
        "from render import preview, OSMesaUnavailableError\n"
        "from sim.design import neutral_design\n"
        "try:\n    preview(neutral_design())\n"
        "except OSMesaUnavailableError as exc:\n    print('caught:', exc)\n"
    )
    completed = run_without_osmesa(tmp_path, "-c", script)
    assert completed.returncode == 0, completed.stderr
    assert completed.stdout.startswith("caught:") and "libosmesa6" in completed.stdout


@pytest.mark.slow
def test_mesh_export_works_without_osmesa(tmp_path):
    script = (
        "from render import export_mesh\nfrom sim.design import neutral_design\n"
        f"export_mesh(neutral_design(), {str(tmp_path / 'r.stl')!r})\n"
    )
    completed = run_without_osmesa(tmp_path, "-c", script)
    assert completed.returncode == 0, completed.stderr
    assert len(trimesh.load(io.BytesIO((tmp_path / "r.stl").read_bytes()), file_type="stl").faces) > 0


# ---------------------------------------------------------------- highlight, default view, which part a pixel shows

# The preview's size in cells on the practice screen at 80x24 (RobotView.picture_cells there).
PREVIEW_CELLS_AT_80X24 = (29, 18)
SIX_LEGS = set_allele(neutral_design(), "num_legs", 6)


def yellow_mask(image: np.ndarray) -> np.ndarray:
    """The highlight's pixels, lit or in shade: red and green high together, little blue."""
    r, g, b = (image[..., channel].astype(int) for channel in range(3))
    return (r > 100) & (g > 0.7 * r) & (b < 0.45 * g)


def terminal_preview(design, **options) -> np.ndarray:
    """The preview at the 80x24 practice screen's glyph pixels, as the app draws it."""
    width, height = picture_pixels(PREVIEW_CELLS_AT_80X24)
    image = preview(design, width=width, height=height, supersample=TERMINAL_SUPERSAMPLE, **options)
    return to_glyph_grid(image)


@pytest.mark.parametrize(
    ("design", "fewest"),
    # Seen from behind (a person's view, lower than the front view before it), the far front leg shows less: the
    # neutral robot's 38 of these pixels, the tutorial's long thin legs 14, a random design's smallest leg 3.
    [(neutral_design(), 30), (SIX_LEGS, 30), (load_design(TUTORIAL_JSON), 12)]
    + [(design_from_genome(np.random.default_rng(seed).random(GENOME_LENGTH)), 3) for seed in range(3)],
    ids=["neutral", "six-legs", "tutorial", "random-0", "random-1", "random-2"],
)
def test_every_leg_highlighted_alone_shows_from_the_default_view(design, fewest):
    morphology = build_morphology(design)
    counts = [
        int(yellow_mask(terminal_preview(design, highlight=morphology.parts_at(f"legs[{leg}]"))).sum())
        for leg in range(design.num_legs)
    ]
    assert min(counts) >= fewest, f"highlight pixels per leg at 80x24: {counts}"


def test_the_old_three_quarter_view_hid_a_leg():
    # What the default view fixes, so the count above can fail: from 45 degrees round and 35 up, one leg is hidden.
    morphology = build_morphology(neutral_design())
    hidden = [
        leg
        for leg in range(4)
        if not yellow_mask(
            terminal_preview(
                morphology, highlight=morphology.parts_at(f"legs[{leg}]"), azimuth_deg=45.0, elevation_deg=35.0
            )
        ).any()
    ]
    assert hidden == [2]


@pytest.mark.parametrize("env", ENVIRONMENT_NAMES)
@pytest.mark.parametrize(
    "design", [neutral_design(), SIX_LEGS, load_design(TUTORIAL_JSON)], ids=["neutral", "six", "tutorial"]
)
def test_no_part_but_the_highlighted_one_is_yellow(env, design):
    assert not yellow_mask(preview(design, env=env)).any(), "yellow without a highlight"
    body = yellow_mask(preview(design, env=env, highlight=(0,)))
    assert body.sum() > 2000


def test_part_ids_say_which_part_each_pixel_shows():
    morphology = build_morphology(SIX_LEGS)
    scene = preview_scene(morphology, supersample=1)
    ids = scene.render_part_ids()
    assert set(np.unique(ids)) == {-1, *range(len(morphology.parts))}
    for leg in range(SIX_LEGS.num_legs):
        parts = morphology.parts_at(f"legs[{leg}]")
        scene.set_highlight(parts)
        scene.set_part_transforms(rest_pose_transforms(morphology, load_environment("ground")))
        drawn, named = yellow_mask(scene.render()), np.isin(ids, parts)
        assert (drawn & named).sum() / (drawn | named).sum() > 0.9, f"leg {leg}: the ids disagree with the picture"


def test_cli_highlights_a_part_and_refuses_a_bad_path(tmp_path, capsys):
    png = tmp_path / "robot.png"
    assert main(["render", str(NEUTRAL_JSON), "--out", str(png), "--highlight", "legs[2].links[1]"]) == 0
    assert 20 < yellow_mask(iio.imread(png)).sum() < 2000
    capsys.readouterr()
    assert main(["render", str(NEUTRAL_JSON), "--out", str(png), "--highlight", "legs[4]"]) == 2
    err = capsys.readouterr().err
    assert "'legs[4]': the design has 4 legs (legs[0] to legs[3])" in err and err.count("\n") == 1
    assert main(["render", str(NEUTRAL_JSON), "--out", str(tmp_path / "robot.glb"), "--highlight", "body"]) == 2
    assert "--highlight applies only to a .png" in capsys.readouterr().err


def test_every_link_of_the_neutral_robot_highlighted_alone_shows():
    # From high up a link can hide under the one above it: the elevation is chosen with every link in view (never
    # with the highlight, which would move the camera as the focus moves).
    morphology = build_morphology(neutral_design())
    paths = [f"legs[{leg}].links[{link}]" for leg in range(4) for link in range(3)]
    counts = [int(yellow_mask(terminal_preview(morphology, highlight=morphology.parts_at(p))).sum()) for p in paths]
    assert min(counts) >= 4, f"highlight pixels per link at 80x24: {counts}"


def test_the_resting_frame_holds_the_whole_robot_of_a_walk_that_ends_upside_down():
    from evorobogami.render.animation import fell_over

    design = design_from_genome(np.random.default_rng(3).random(GENOME_LENGTH))
    result = simulate(design, "ground", duration_s=4.0)
    assert fell_over(result), "this random design was seen to end on its back"
    frames = animation_frames(result, design, width=58, height=72, supersample=1, caption=False,
                              draw=lambda scene: scene.render_part_ids())
    last = frames[-1]
    edges = np.concatenate([last[0], last[-1], last[:, 0], last[:, -1]])
    assert (last >= 0).sum() > 200 and not (edges >= 0).any(), "the robot is cut at the view's edge"


# ---------------------------------------------------------------- the view a participant sees first


@pytest.mark.parametrize("name", sorted(DESIGNS))
def test_the_highlight_never_moves_the_camera(name):
    """Focus moving from control to control changes only which part is yellow: the picture does not jump."""
    morphology = build_morphology(DESIGNS[name])
    plain = preview_scene(morphology, width=64, height=48, supersample=1)
    pose = plain.scene.get_pose(plain.camera_node)
    for leg in range(morphology.design.num_legs):
        for part in (*morphology.joint_parts(leg), morphology.parts_at(f"legs[{leg}]")):
            parts = part if isinstance(part, tuple) else (part,)
            lit = preview_scene(morphology, width=64, height=48, supersample=1, highlight=parts)
            assert np.array_equal(lit.scene.get_pose(lit.camera_node), pose), f"camera moved for {parts}"


@pytest.mark.parametrize("name", sorted(DESIGNS))
def test_the_default_view_is_from_behind_with_left_legs_on_the_left_and_forward_marked(name):
    """As a person standing behind the robot sees it: its left legs left of its right ones, nothing mirrored;
    the chevrons that mark +x on the ground are in the picture."""
    from evorobogami.render.scene import MARKING_ID

    morphology = build_morphology(DESIGNS[name])
    scene = preview_scene(morphology, env="practice", width=160, height=120, supersample=1)
    ids = scene.render_part_ids(ground=True)
    columns = np.arange(ids.shape[1])[None, :].repeat(ids.shape[0], axis=0)

    def mean_column(side: str) -> float:
        legs = [leg for leg in range(morphology.design.num_legs) if side in morphology.leg_position(leg)]
        shown = np.isin(ids, [p for leg in legs for p in morphology.joint_parts(leg)])
        assert shown.sum() > 20, f"the {side} legs are hidden"
        return float(columns[shown].mean())

    assert mean_column("left") < mean_column("right")
    assert (ids == MARKING_ID).sum() > 20, "no chevron marks the walking direction"


def test_the_chevrons_point_along_plus_x_on_the_start_line():
    from evorobogami.render.scene import MARKING_SPACING_M, marking_triangles

    for name in ENVIRONMENT_NAMES:
        env = load_environment(name)
        corners = marking_triangles(env).reshape(-1, 24, 3)  # one chevron: two arms, 4 triangles each
        assert len(corners) > 2 / MARKING_SPACING_M
        for chevron in corners:
            tip = chevron[np.argmax(chevron[:, 0])]
            assert abs(tip[1] - env.start_xy_m[1]) < 0.01  # the point is on the line the robot starts on
            assert (chevron[:, 1].max() > env.start_xy_m[1]) and (chevron[:, 1].min() < env.start_xy_m[1])
        lift = corners[..., 2] - env.height_at(corners[..., 0], corners[..., 1])
        assert np.allclose(lift, lift.flat[0])  # on the surface, just above it, wherever the terrain goes
