"""Renderer benchmark: `python bench/bench_render.py [--repeats N]`.

Prints, on this machine: the first preview of the process (OSMesa context and
shader compilation included); a warm preview at 320x240 per environment
(median of N); and for the neutral and tutorial designs on Ground, a full
30 s simulation followed by its 320x240 walk GIF at the defaults (3x, 10 fps,
101 frames), split into drawing the frames and encoding the GIF. The targets
(issue 3) are a preview in at most 0.2 s and a GIF in at most 3 s after the
simulation. The load average is printed too: the machine is shared, and
llvmpipe renders on every core it finds.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import numpy as np

from evorobogami.render.animation import animation_frames, gif_bytes
from evorobogami.render.stills import preview
from evorobogami.sim.design import load_design, neutral_design
from evorobogami.sim.environments import ENVIRONMENT_NAMES
from evorobogami.sim.simulation import simulate

REPO = Path(__file__).resolve().parent.parent
PREVIEW_TARGET_S = 0.2
GIF_TARGET_S = 3.0


def timed(function, *args, **kwargs):
    start = time.perf_counter()
    value = function(*args, **kwargs)
    return value, time.perf_counter() - start


def verdict(seconds: float, target: float) -> str:
    return "ok" if seconds <= target else f"OVER the {target:g} s target"


def six_leg_mixed_design():
    from evorobogami.sim.design import set_allele

    design = load_design(REPO / "data" / "designs" / "tutorial.json")
    for leg in range(design.num_legs):
        design = set_allele(design, f"legs[{leg}].num_links", 2 if leg % 2 else 3)
    return design


def glyph_figures(repeats: int) -> None:
    import numpy as np

    from evorobogami.render.animation import frame_captions
    from evorobogami.tui.cells import picture_pixels, quadrant_reconstruction, to_glyph_grid
    from evorobogami.tui.rendering import ANIMATION_FPS, TERMINAL_SUPERSAMPLE, PreviewRenderer, TerminalWalk

    designs = {"neutral": neutral_design(), "6-leg mixed": six_leg_mixed_design()}
    for cells in [(25, 17), (32, 23), (40, 17), (80, 21)]:
        for name, design in designs.items():
            # The finer grid, square pixels: what either encoding tries to show.
            reference = preview(design, env="practice", width=cells[0] * 2, height=cells[1] * 4,
                                supersample=TERMINAL_SUPERSAMPLE).astype(int)
            # Half blocks ("▀", the encoding before quadrants, no longer in the app): 1x2 pixels a cell, each exact.
            half = preview(design, env="practice", width=cells[0], height=cells[1] * 2,
                           supersample=TERMINAL_SUPERSAMPLE)
            width, height = picture_pixels(cells)
            drawn = preview(design, env="practice", width=width, height=height, supersample=TERMINAL_SUPERSAMPLE)
            quadrants = quadrant_reconstruction(to_glyph_grid(drawn))
            # Each shown pixel covers reference pixels: half blocks 2x2 of them, quadrants 1 wide x 2 tall.
            pictures = {"half": np.repeat(np.repeat(half, 2, axis=0), 2, axis=1).astype(int),
                        "quadrant": np.repeat(quadrants, 2, axis=0).astype(int)}
            errors = {glyphs: float(np.abs(shown - reference).mean()) for glyphs, shown in pictures.items()}
            print(f"{cells[0]}x{cells[1]} cells, {name:<11}: mean colour error half blocks {errors['half']:5.2f}, "
                  f"quadrants {errors['quadrant']:5.2f} ({1 - errors['quadrant'] / errors['half']:+.0%} less)")


    renderer = PreviewRenderer(graphics_protocol=False)
    design = designs["6-leg mixed"]
    result = simulate(design, "practice")
    for cells in [(32, 23), (80, 21)]:
        times = [timed(renderer._draw_preview, design, "practice", cells)[1] for _ in range(repeats)]
        walk = TerminalWalk(result, design, "practice", tuple(frame_captions(result, fps=ANIMATION_FPS)))
        frames, walk_s = timed(lambda walk=walk, cells=cells: list(renderer.walk_pictures(walk, cells)))
        print(f"terminal picture {cells[0]}x{cells[1]} cells: preview {statistics.median(times) * 1000:5.1f} ms, "
              f"walk {len(frames)} frames {walk_s:4.2f} s (once per simulation; a replay swaps prepared lines)")
    renderer.close()


# ---------------------------------------------------------------- --walk: the study app's walk, old path and new

# The robot view's picture cells in the practice screen at 80x24 and 100x30, and the full view at 80x24.
WALK_CELLS = {"80x24": (25, 17), "100x30": (32, 23), "full view 80x24": (80, 21)}
WALK_RATIO_TARGET = 0.4
FIRST_FRAME_TARGET_S = 0.3


class _OldStyleCache(dict):
    """The app's styles before: one cache per walk, keyed by the cell's two colours as a tuple."""

    def __missing__(self, key):
        from rich.color import Color
        from rich.style import Style

        style = Style(color=Color.from_rgb(*key[:3]), bgcolor=Color.from_rgb(*key[3:]))
        self[key] = style
        return style


def _old_strips(glyphs, foreground, background, styles):
    """The app's lines before: a Python loop over every cell."""
    from rich.segment import Segment
    from textual.strip import Strip

    lines = []
    colours = np.concatenate([foreground, background], axis=2).tolist()
    for row_glyphs, row_colours in zip(glyphs.tolist(), colours, strict=True):
        segments = []
        run_text, run_key = "", None
        for glyph, colour in zip(row_glyphs, row_colours, strict=True):
            key = tuple(colour)
            if key != run_key and run_text:
                segments.append(Segment(run_text, styles[run_key]))
                run_text = ""
            run_key = key
            run_text += glyph
        if run_text:
            segments.append(Segment(run_text, styles[run_key]))
        lines.append(Strip(segments, len(row_glyphs)))
    return tuple(lines)


def _old_quadrant_cells(image):
    """The quadrant split before: all 16 masks, float64 tensordot."""
    from evorobogami.tui.cells import _QUADRANT_MASKS

    rows, columns = image.shape[0] // 2, image.shape[1] // 2
    cells = image[: rows * 2, : columns * 2].reshape(rows, 2, columns, 2, 3).transpose(0, 2, 1, 3, 4)
    pixels = cells.reshape(rows, columns, 4, 3).astype(float)
    masks = _QUADRANT_MASKS.astype(float)
    count_in = masks.sum(axis=1)[:, None, None, None]
    count_out = 4 - count_in
    sum_in = np.tensordot(masks, pixels, axes=([1], [2]))
    sum_out = pixels.sum(axis=2)[None] - sum_in
    mean_in = sum_in / np.maximum(count_in, 1)
    mean_out = sum_out / np.maximum(count_out, 1)
    score = (sum_in * mean_in).sum(axis=3) + (sum_out * mean_out).sum(axis=3)
    best = score.argmax(axis=0)
    pick = best[None, :, :, None]
    foreground = np.take_along_axis(mean_in, pick, axis=0)[0]
    background = np.take_along_axis(mean_out, pick, axis=0)[0]
    full = best == 15
    background[full] = foreground[full]
    empty = best == 0
    foreground[empty] = background[empty]
    return best, np.rint(foreground).astype(np.uint8), np.rint(background).astype(np.uint8)


def _old_lines(image, styles):
    from evorobogami.tui.cells import QUADRANT_GLYPHS, to_glyph_grid

    best, foreground, background = _old_quadrant_cells(to_glyph_grid(image))
    return _old_strips(np.asarray(list(QUADRANT_GLYPHS))[best], foreground, background, styles)


def _rebuilding_set_part_transforms(self, transforms):
    """``RobotScene.set_part_transforms`` before: a new robot mesh (vertex array, buffers) every frame."""
    import pyrender

    from evorobogami.render.scene import _with_alpha, shade

    transforms = np.asarray(transforms, dtype=float)
    rotations, translations = transforms[:, :3, :3], transforms[:, :3, 3]
    positions = np.einsum("pij,pvj->pvi", rotations, self._local_positions) + translations[:, None, :]
    normals = np.einsum("pij,pvj->pvi", rotations, self._local_normals).reshape(-1, 3)
    primitive = pyrender.Primitive(
        positions=positions.reshape(-1, 3),
        color_0=_with_alpha(self._vertex_colours * shade(normals)[:, None]),
        material=self._robot_material,
    )
    if self._robot_node is not None:
        self.scene.remove_node(self._robot_node)
    self._robot_node = self.scene.add(pyrender.Mesh(primitives=[primitive], name="robot"))
    self._world_positions = positions.reshape(-1, 3)
    if self._id_node is not None:
        self._id_scene.remove_node(self._id_node)
        self._id_node = None


def old_scene():
    """Within: scenes rebuild the robot's mesh every frame, as before."""
    from unittest import mock

    from evorobogami.render.scene import RobotScene

    return mock.patch.object(RobotScene, "set_part_transforms", _rebuilding_set_part_transforms)


def cpu_timed(function, *args, **kwargs):
    """(value, process CPU s, wall s): CPU of every thread of this process."""
    cpu, wall = time.process_time(), time.perf_counter()
    value = function(*args, **kwargs)
    return value, time.process_time() - cpu, time.perf_counter() - wall


def _shown(frames_lines) -> np.ndarray:
    """(frames, R, C, 2) int: what each cell shows, as (foreground, background) packed colours, from the lines."""
    out = []
    for lines in frames_lines:
        rows = []
        for line in lines:
            row = []
            for segment in line:
                fg, bg = segment.style.color.get_truecolor(), segment.style.bgcolor.get_truecolor()
                row += [(*fg, *bg)] * len(segment.text)
            rows.append(row)
        out.append(rows)
    return np.asarray(out, dtype=int)


def _glyphs(frames_lines) -> list[str]:
    return ["".join(segment.text for line in lines for segment in line) for lines in frames_lines]


def shown_pixels(frames_lines) -> np.ndarray:
    """(frames, 2R, 2C, 3) int: the quadrant pixels the lines show (glyph masks painted in their two colours)."""
    from evorobogami.tui.cells import _QUADRANT_MASKS, QUADRANT_GLYPHS

    colours = _shown(frames_lines)
    masks = np.asarray([[QUADRANT_GLYPHS.index(g) for g in text] for text in _glyphs(frames_lines)])
    frames, rows, columns = colours.shape[:3]
    masks = _QUADRANT_MASKS[masks.reshape(frames, rows, columns)]  # (F, R, C, 4)
    shown = np.where(masks[..., None], colours[..., None, :3], colours[..., None, 3:])
    return shown.reshape(frames, rows, columns, 2, 2, 3).transpose(0, 1, 3, 2, 4, 5).reshape(
        frames, rows * 2, columns * 2, 3
    )


def walk_figures(env: str) -> None:
    from evorobogami import render
    from evorobogami.tui.rendering import PreviewRenderer

    design = neutral_design()
    render.warm_up()
    result, sim_cpu, sim_wall = cpu_timed(simulate, design, env)
    print(f"simulation of the neutral robot, 30 s on {env}: CPU {sim_cpu:.2f} s, wall {sim_wall:.2f} s")
    renderer = PreviewRenderer(graphics_protocol=False)
    for label, cells in WALK_CELLS.items():
        walk_at_size(renderer, result, design, env, label, cells, sim_cpu)
    for label, cells in list(WALK_CELLS.items())[:2]:
        first_frame_at_size(renderer, result, design, env, label, cells)
    renderer.close()
    contention_figures(env)


def _walk_options() -> dict[str, object]:
    from evorobogami.tui import rendering

    return {"fps": rendering.ANIMATION_FPS, "caption": False, **rendering.View().walk_camera()}


def old_walk_lines(result, design, env, cells, styles):
    """The walk as the app prepared it before: frames 3x supersampled, robot mesh rebuilt, a loop over cells."""
    from evorobogami import render
    from evorobogami.tui import cells, memory, rendering

    width, height = cells.picture_pixels(cells)
    with old_scene():
        images = render.animation_frames(result, design, env, width=width, height=height,
                                         supersample=rendering.TERMINAL_SUPERSAMPLE, **_walk_options())
    with memory.long_lived_objects():
        return [_old_lines(image, styles) for image in images]


def walk_at_size(renderer, result, design, env, label, cells, sim_cpu) -> None:
    from evorobogami import render
    from evorobogami.tui import cells, memory, rendering
    from evorobogami.tui.cells import picture_pixels, terminal_lines
    from evorobogami.tui.rendering import TerminalWalk

    width, height = picture_pixels(cells)
    options = _walk_options()
    with old_scene():
        old_images, old_frame_cpu, old_frame_wall = cpu_timed(
            render.animation_frames, result, design, env, width=width, height=height,
            supersample=rendering.TERMINAL_SUPERSAMPLE, **options,
        )
    old_styles = _OldStyleCache()
    with memory.long_lived_objects():  # as the app makes them: no collection while they are made
        old_lines, old_line_cpu, old_line_wall = cpu_timed(lambda: [_old_lines(i, old_styles) for i in old_images])
    new_images, new_frame_cpu, new_frame_wall = cpu_timed(
        lambda: list(render.iter_animation_frames(result, design, env, width=width, height=height,
                                                  supersample=rendering.WALK_SUPERSAMPLE, **options))
    )
    rendering._WALK_STYLES.clear()  # a first walk: no style made by an earlier one
    styles = rendering._WALK_STYLES
    with memory.long_lived_objects():
        new_lines, new_line_cpu, new_line_wall = cpu_timed(
            lambda: [terminal_lines(i, styles, rendering.WALK_COLOUR_STEP) for i in new_images]
        )
    new_styles = len(styles)
    # The app's own path, frames and lines interleaved as it draws them (one pass, end to end; styles made).
    walk = TerminalWalk(result, design, env, tuple(render.frame_captions(result, fps=rendering.ANIMATION_FPS)))
    pictures, app_cpu, app_wall = cpu_timed(lambda: list(renderer.walk_pictures(walk, cells)))
    old_total, new_total = old_frame_cpu + old_line_cpu, new_frame_cpu + new_line_cpu
    error = np.abs(shown_pixels(new_lines) - shown_pixels(old_lines))
    print(f"walk at {label} ({cells[0]}x{cells[1]} cells, {len(new_images)} frames), CPU (wall):")
    print(f"  old: frames {old_frame_cpu:.3f} s ({old_frame_wall:.3f}) + lines {old_line_cpu:.3f} s "
          f"({old_line_wall:.3f}), {len(old_styles)} styles = {old_total:.3f} s, "
          f"{old_total / sim_cpu:.2f}x the simulation's CPU")
    print(f"  new: frames {new_frame_cpu:.3f} s ({new_frame_wall:.3f}) + lines {new_line_cpu:.3f} s "
          f"({new_line_wall:.3f}), {new_styles} styles = {new_total:.3f} s, "
          f"{new_total / sim_cpu:.2f}x the simulation's CPU  "
          f"[{'ok' if new_total <= WALK_RATIO_TARGET * sim_cpu else 'OVER'} the {WALK_RATIO_TARGET:g}x target]; "
          f"as the app draws it (one pass, styles already made) {app_cpu:.3f} s ({app_wall:.3f}), "
          f"{app_cpu / sim_cpu:.2f}x, {len(pictures)} frames")
    print(f"  colour error of the new pictures against the old (0-255 a channel, per shown pixel): mean "
          f"{error.mean():.2f}, 95th percentile {np.percentile(error, 95):.0f}; from the rounding alone "
          f"at most {rendering.WALK_COLOUR_STEP // 2}")


def first_frame_at_size(renderer, result, design, env, label, cells) -> None:
    """Before, every frame was drawn (and made into lines) before the first was shown; now the first is shown
    as soon as it is drawn."""
    import asyncio

    from evorobogami.tui import cells, rendering

    async def first_frame():
        started = time.perf_counter()
        walk = await renderer.animation(result, design, env, width=cells[0], height=cells[1])
        first = time.perf_counter() - started
        await walk.finished()
        return first, time.perf_counter() - started, walk

    _, _, old_wall = cpu_timed(old_walk_lines, result, design, env, cells, _OldStyleCache())
    first, whole, walk = asyncio.run(first_frame())
    print(f"first walk frame at {label}, from the fitness: old {old_wall:.3f} s (every frame drawn first), "
          f"new {first:.3f} s (all {walk.drawn} drawn, paced, after {whole:.3f} s, while it plays at "
          f"{rendering.ANIMATION_FPS:g} frames a second)  [{verdict(first, FIRST_FRAME_TARGET_S)}]")


def _pinned(cpu: int) -> None:
    os.sched_setaffinity(0, {cpu})


def _draw_walks(renderer, result, design, env, core, paced, stop) -> None:
    """Draw walks over and over on ``core`` (paced as the app draws a walk that plays, or at full speed as before)
    until ``stop``."""
    from evorobogami import render
    from evorobogami.tui.rendering import TerminalWalk, View

    _pinned(core)
    while not stop.is_set():
        walk = TerminalWalk(result, design, env, tuple(render.frame_captions(result, fps=10.0)))
        walk._stop = stop  # one event stops this walk and the loop
        renderer._draw_walk(walk, WALK_CELLS["100x30"], View(), False, lambda: None, paced)


def contention_figures(env: str) -> None:
    """A simulation and walks being drawn on one core: how much the walks slow the simulation, drawn at full
    speed (as every walk was before) and paced (as the app draws a walk that plays)."""
    import threading
    from concurrent.futures import ProcessPoolExecutor

    from evorobogami.tui.rendering import PreviewRenderer

    core = min(os.sched_getaffinity(0))
    design = neutral_design()
    result = simulate(design, env, duration_s=30.0)
    with ProcessPoolExecutor(1, initializer=_pinned, initargs=(core,)) as pool:
        pool.submit(simulate, design, env, duration_s=1.0).result()  # started and warm
        alone = []
        for _ in range(2):
            started = time.perf_counter()
            pool.submit(simulate, design, env).result()
            alone.append(time.perf_counter() - started)
        figures = {}
        for name, paced in (("old (walks drawn at full speed)", False), ("new (paced)", True)):
            renderer = PreviewRenderer(graphics_protocol=False)
            stop = threading.Event()
            drawer = threading.Thread(target=_draw_walks, args=(renderer, result, design, env, core, paced, stop))
            drawer.start()
            time.sleep(0.3)
            started = time.perf_counter()
            pool.submit(simulate, design, env).result()
            figures[name] = time.perf_counter() - started
            stop.set()
            drawer.join()
            renderer.close()
    base = min(alone)
    print(f"a simulation and walks being drawn on one core: the simulation alone {base:.2f} s wall; "
          + "; ".join(f"{name}: {wall:.2f} s ({wall / base:.2f}x)" for name, wall in figures.items()))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats per figure (default: 5)")
    parser.add_argument("--glyphs", action="store_true", help="measure the study app's terminal pictures instead")
    parser.add_argument("--walk", action="store_true",
                        help="measure the study app's walk instead: simulation, frames and lines, old and new")
    parser.add_argument("--env", default="ground", choices=ENVIRONMENT_NAMES, help="the walk's environment (--walk)")
    args = parser.parse_args()
    repeats = max(1, args.repeats)
    if args.walk:
        print(f"load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
        walk_figures(args.env)
        print(f"load average at end: {os.getloadavg()[0]:.2f}")
        return
    if args.glyphs:
        print(f"load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
        glyph_figures(repeats)
        print(f"load average at end: {os.getloadavg()[0]:.2f}")
        return
    print(f"load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")

    _, first = timed(preview, neutral_design())
    print(f"first preview (context + shaders): {first * 1000:7.1f} ms")
    for env in ENVIRONMENT_NAMES:
        times = [timed(preview, neutral_design(), env=env)[1] for _ in range(repeats)]
        median = statistics.median(times)
        print(f"preview 320x240 on {env:<8}: median {median * 1000:6.1f} ms, max {max(times) * 1000:6.1f} ms  "
              f"[{verdict(median, PREVIEW_TARGET_S)}]")

    designs = {"neutral": neutral_design(), "tutorial": load_design(REPO / "data" / "designs" / "tutorial.json")}
    for name, design in designs.items():
        result, simulating = timed(simulate, design, "ground")
        draws, old_draws, encodes, totals, sizes, counts = [], [], [], [], [], []
        for _ in range(repeats):
            with old_scene():  # the robot's mesh rebuilt every frame, as before
                _, old_drawing = timed(animation_frames, result, design, "ground")
            frames, drawing = timed(animation_frames, result, design, "ground")
            data, encoding = timed(gif_bytes, frames, 10.0)
            old_draws.append(old_drawing)
            draws.append(drawing)
            encodes.append(encoding)
            totals.append(drawing + encoding)
            sizes.append(len(data))
            counts.append(len(frames))
        total = statistics.median(totals)
        per_frame = statistics.median(draws) / counts[0]
        old_per_frame = statistics.median(old_draws) / counts[0]
        print(f"walk GIF {name:<8} on ground: simulation {simulating:5.2f} s, then {counts[0]} frames "
              f"{statistics.median(draws):5.2f} s ({per_frame * 1000:4.1f} ms/frame; old path "
              f"{old_per_frame * 1000:4.1f} ms/frame, {old_per_frame / per_frame:.2f}x) + GIF "
              f"{statistics.median(encodes):5.2f} s = {total:5.2f} s median (max {max(totals):5.2f} s), "
              f"{sizes[0] / 1e6:.2f} MB  [{verdict(total, GIF_TARGET_S)}]")
    print(f"load average at end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
