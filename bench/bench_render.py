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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats per figure (default: 5)")
    args = parser.parse_args()
    repeats = max(1, args.repeats)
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
