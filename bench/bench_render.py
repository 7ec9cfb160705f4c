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

from evorobogami.render.animation import animation_frames, gif_bytes
from evorobogami.render.stills import preview
from evorobogami.sim.design import load_design, neutral_design
from evorobogami.sim.environments import ENVIRONMENT_NAMES
from evorobogami.sim.simulate import simulate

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

    from evorobogami.tui.rendering import (
        HALF,
        QUADRANT,
        TERMINAL_SUPERSAMPLE,
        PreviewRenderer,
        picture_pixels,
        quadrant_reconstruction,
        to_glyph_grid,
    )

    designs = {"neutral": neutral_design(), "6-leg mixed": six_leg_mixed_design()}
    for cells in [(25, 17), (32, 23), (40, 17), (80, 21)]:
        for name, design in designs.items():
            # The finer grid, square pixels: what either encoding tries to show.
            reference = preview(design, env="practice", width=cells[0] * 2, height=cells[1] * 4,
                                supersample=TERMINAL_SUPERSAMPLE).astype(int)
            pictures = {}
            for glyphs in (HALF, QUADRANT):
                width, height = picture_pixels(cells, glyphs)
                drawn = preview(design, env="practice", width=width, height=height, supersample=TERMINAL_SUPERSAMPLE)
                grid = to_glyph_grid(drawn, glyphs)
                shown = grid if glyphs == HALF else quadrant_reconstruction(grid)
                # Each shown pixel covers reference pixels: half blocks 2x2 of them, quadrants 1 wide x 2 tall.
                scale = (2, 2) if glyphs == HALF else (2, 1)
                pictures[glyphs] = np.repeat(np.repeat(shown, scale[0], axis=0), scale[1], axis=1).astype(int)
            errors = {glyphs: float(np.abs(shown - reference).mean()) for glyphs, shown in pictures.items()}
            print(f"{cells[0]}x{cells[1]} cells, {name:<11}: mean colour error half blocks {errors[HALF]:5.2f}, "
                  f"quadrants {errors[QUADRANT]:5.2f} ({1 - errors[QUADRANT] / errors[HALF]:+.0%} less)")


    renderer = PreviewRenderer(glyphs=QUADRANT, graphics_protocol=False)
    design = designs["6-leg mixed"]
    result = simulate(design, "practice")
    for cells in [(32, 23), (80, 21)]:
        times = [timed(renderer._draw_preview, design, "practice", cells)[1] for _ in range(repeats)]
        walk, walk_s = timed(renderer._draw_walk, result, design, "practice", cells)
        print(f"terminal picture {cells[0]}x{cells[1]} cells: preview {statistics.median(times) * 1000:5.1f} ms, "
              f"walk {len(walk)} frames {walk_s:4.2f} s (once per simulation; a replay swaps prepared lines)")
    renderer.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats per figure (default: 5)")
    parser.add_argument("--glyphs", action="store_true", help="measure the study app's terminal pictures instead")
    args = parser.parse_args()
    repeats = max(1, args.repeats)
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
        draws, encodes, totals, sizes, counts = [], [], [], [], []
        for _ in range(repeats):
            frames, drawing = timed(animation_frames, result, design, "ground")
            data, encoding = timed(gif_bytes, frames, 10.0)
            draws.append(drawing)
            encodes.append(encoding)
            totals.append(drawing + encoding)
            sizes.append(len(data))
            counts.append(len(frames))
        total = statistics.median(totals)
        per_frame = statistics.median(draws) / counts[0]
        print(f"walk GIF {name:<8} on ground: simulation {simulating:5.2f} s, then {counts[0]} frames "
              f"{statistics.median(draws):5.2f} s ({per_frame * 1000:4.1f} ms/frame) + GIF "
              f"{statistics.median(encodes):5.2f} s = {total:5.2f} s median (max {max(totals):5.2f} s), "
              f"{sizes[0] / 1e6:.2f} MB  [{verdict(total, GIF_TARGET_S)}]")
    print(f"load average at end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
