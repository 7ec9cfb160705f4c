"""render's subcommand: `render DESIGN.json --env ENV --out FILE` (.png preview, .gif walk, .glb/.stl mesh).

``--highlight PATH`` draws one part of a .png preview in the highlight colour,
as the study app does for the part being edited.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from evorobogami.sim.design import Design

MIN_GIF_FPS = 0.01
OUTPUT_KINDS = {".png": "preview", ".gif": "walk animation", ".glb": "mesh", ".stl": "mesh"}


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from evorobogami.sim.environments import ENVIRONMENT_NAMES

    render = subparsers.add_parser(
        "render",
        help="draw a design: a preview (.png), its simulated walk (.gif) or its mesh (.glb, .stl)",
        description="Draw a design offscreen (OSMesa). The output's suffix picks what is drawn: .png a still "
        "preview, .gif a simulation of the walk animated, .glb or .stl the robot's mesh.",
    )
    render.add_argument("design", help="design JSON file")
    render.add_argument("--env", choices=ENVIRONMENT_NAMES, default="ground", help="environment (default: ground)")
    render.add_argument("--out", required=True, help="output file: .png, .gif, .glb or .stl")
    render.add_argument("--duration", type=float, default=None, help="simulated seconds for a .gif (default: 30)")
    render.add_argument("--width", type=int, default=320, help="image width in pixels (default: 320)")
    render.add_argument("--height", type=int, default=240, help="image height in pixels (default: 240)")
    render.add_argument("--speedup", type=float, default=None, help="playback speed-up of a .gif (default: 3)")
    render.add_argument("--fps", type=float, default=None, help="frames per second of a .gif (default: 10)")
    render.add_argument("--force", action="store_true",
                        help="write --out even inside a data or run folder, or over a file of saved data")
    render.add_argument(
        "--highlight", metavar="PATH", default=None,
        help="draw this part of a .png in yellow, as the study app shows the part being edited: body, legs[2] "
        "(a whole leg) or legs[2].links[1] (one link); 0-based, as in the design's error messages",
    )
    render.set_defaults(handler=run_render)


def run_render(args: argparse.Namespace) -> int:
    from evorobogami.render.errors import RenderError

    out = Path(args.out)
    suffix = out.suffix.lower()
    if suffix not in OUTPUT_KINDS:
        raise RenderError(f"--out must end in {', '.join(OUTPUT_KINDS)} (got '{out.name}')")
    walk_options = {"--duration": args.duration, "--speedup": args.speedup, "--fps": args.fps}
    given = [name for name, value in walk_options.items() if value is not None]
    if given and suffix != ".gif":
        verb = "applies" if len(given) == 1 else "apply"
        raise RenderError(f"{' and '.join(given)} {verb} only to a .gif")
    if args.highlight is not None and suffix != ".png":
        raise RenderError("--highlight applies only to a .png")
    if not out.parent.is_dir():
        raise RenderError(f"cannot write {out}: folder {out.parent} does not exist")
    from evorobogami.records import refuse_output_over_records

    refuse_output_over_records(out, force=args.force, error=RenderError)

    from evorobogami.sim.design import load_design

    design = load_design(args.design)
    if suffix in (".glb", ".stl"):
        from evorobogami.render.mesh_export import export_mesh

        export_mesh(design, out)
        print(f"wrote {out} (mesh)")
        return 0
    if suffix == ".png":
        from evorobogami.render.files import write_output
        from evorobogami.render.stills import preview_png_bytes
        from evorobogami.sim.morphology import build_morphology

        morphology = build_morphology(design)
        highlight = () if args.highlight is None else morphology.parts_at(args.highlight)
        image = preview_png_bytes(morphology, env=args.env, width=args.width, height=args.height, highlight=highlight)
        write_output(out, image)
        shown = "" if args.highlight is None else f", {args.highlight} highlighted"
        print(f"wrote {out} (preview on {args.env}, {args.width}x{args.height}{shown})")
        return 0
    return _render_walk(args, design, out)


def _render_walk(args: argparse.Namespace, design: Design, out: Path) -> int:
    from evorobogami.render.animation import DEFAULT_FPS, DEFAULT_SPEEDUP, check_frame_count, save_animation
    from evorobogami.render.errors import RenderError
    from evorobogami.sim.simulation import DURATION_S, simulate

    duration = DURATION_S if args.duration is None else args.duration
    if not 0 < duration <= 600:
        raise RenderError(f"--duration must be in (0, 600] seconds, got {duration}")
    speedup = DEFAULT_SPEEDUP if args.speedup is None else args.speedup
    fps = DEFAULT_FPS if args.fps is None else args.fps
    if fps < MIN_GIF_FPS:  # a GIF stores a frame's duration in 1/100 s in 16 bits: at most 655.35 s a frame
        raise RenderError(f"--fps must be at least {MIN_GIF_FPS:g} (a GIF shows a frame for at most 655 s), "
                          f"got {fps:g}")
    check_frame_count(duration, speedup, fps)  # before the simulation, and before any frame array is made
    result = simulate(design, args.env, duration_s=duration)
    save_animation(result, design, args.env, out, width=args.width, height=args.height, speedup=speedup, fps=fps)
    outcome = f"failed evaluation ({result.reason})" if result.failed else f"fitness {result.fitness:.4f} m"
    print(f"wrote {out} (walk on {args.env}, {result.sim_seconds:.1f} s simulated, {outcome})")
    return 0
