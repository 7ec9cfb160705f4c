"""The walk of a simulation result as an animated GIF, sped up, with time and fitness overlaid.

Frame k shows simulated time ``k * speedup / fps`` (the trajectory sample
nearest to it), from 0 up to the end of the run, and the last frame shows the
end itself, so a 30 s run at 3x and 10 fps has ``frame_count(30, 3, 10) == 101``
frames, 100 ms each, with the last frame held for ``FINAL_HOLD_MS`` so the
final fitness can be read. The scene is built once per animation and only its
poses change per frame. The camera looks from a fixed direction (behind the robot and
a little to its left, as the preview does, unless the caller turns it; raised where the terrain
would hide a part, as in the Valley) and follows the body's path smoothed over
``CAMERA_SMOOTHING_S`` so the gait's bounce does not shake the picture; it is
framed so that the robot at the start and at the end spans at most
``CAMERA_FILL`` of the view (a robot that ends sprawled or tipped is not cut).
The caption gives the simulated time and the fitness so far (the paper's
dx - 0.5 |dy| of the body); the last frame's is the result's recorded fitness,
and says when the robot fell over (ended tipped more than ``FELL_OVER_TILT_DEG``):
drawn into the GIF's frames, or (``caption=False``, for a terminal, where
text inside a picture of a few dozen pixels cannot be read) returned by
``frame_captions`` to be shown as text beside the picture.
"""

from __future__ import annotations

import functools
import io
import math
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from evorobogami.render.errors import RenderError
from evorobogami.render.files import write_output
from evorobogami.render.stills import resolve_environment, resolve_morphology
from evorobogami.sim.design import Design
from evorobogami.sim.environments import Environment
from evorobogami.sim.simulation import Result, fitness_of

if TYPE_CHECKING:
    from evorobogami.render.scene import RobotScene

DEFAULT_SPEEDUP = 3.0
DEFAULT_FPS = 10.0
FINAL_HOLD_MS = 1500
# As the preview's (render.stills.PREVIEW_AZIMUTH_DEG): from behind the robot and a little to its left, its left
# legs on the picture's left; it walks away up the picture, along the chevrons on the ground.
CAMERA_AZIMUTH_DEG = 150.0
CAMERA_ELEVATION_DEG = 30.0
CAMERA_FILL = 0.85  # the robot at the start spans this share of the view: room for its steps and sway
CAMERA_SMOOTHING_S = 1.0
MAX_FRAMES = 2000
PALETTE_SAMPLE_FRAMES = 6
MAX_SAMPLE_GAP_S = 1.0
FELL_OVER_TILT_DEG = 60.0


def frame_count(duration_s: float, speedup: float, fps: float) -> int:
    """Frames for ``duration_s`` of simulated time: one every ``speedup / fps`` s, both ends included (the
    last one sooner when the duration is not a whole number of steps)."""
    return math.ceil(duration_s * fps / speedup - 1e-9) + 1


def check_frame_count(duration_s: float, speedup: float, fps: float) -> None:
    """RenderError unless the walk fits ``MAX_FRAMES``: checked before any array of frame times is made."""
    _check_rates(speedup, fps)
    frames = duration_s * fps / speedup  # a float: a tiny speed-up gives a huge (or infinite) count, not an error
    if not frames + 1 <= MAX_FRAMES:
        raise RenderError(f"{duration_s:g} s at speed-up {speedup:g} and {fps:g} fps is {frames + 1:.3g} frames, "
                          f"too many (at most {MAX_FRAMES}): raise --speedup or lower --fps")


def frame_sample_indices(times: np.ndarray, speedup: float, fps: float) -> np.ndarray:
    """Trajectory sample shown by each frame: the one nearest to the frame's simulated time; the last frame
    shows the last sample, where the recorded fitness was taken."""
    end = float(times[-1])
    check_frame_count(end, speedup, fps)
    frame_times = np.minimum(np.arange(frame_count(end, speedup, fps)) * (speedup / fps), end)
    after = np.clip(np.searchsorted(times, frame_times), 1, len(times) - 1)
    before = after - 1
    nearer_before = (frame_times - times[before]) <= (times[after] - frame_times)
    indices: np.ndarray = np.where(nearer_before, before, after)
    return indices


def _check_rates(speedup: float, fps: float) -> None:
    if not (math.isfinite(speedup) and speedup > 0):
        raise RenderError(f"speedup must be a positive number, got {speedup}")
    if not (math.isfinite(fps) and 0 < fps <= 50):
        raise RenderError(f"fps must be in (0, 50], got {fps}")


def _smoothed_path(times: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """(T, 3) moving average of ``positions`` over a window of ``CAMERA_SMOOTHING_S``, clamped at the ends."""
    step = float(np.median(np.diff(times))) if len(times) > 1 else 1.0
    half = max(0, round(CAMERA_SMOOTHING_S / step / 2))
    padded = np.concatenate(
        [np.repeat(positions[:1], half, axis=0), positions, np.repeat(positions[-1:], half, axis=0)]
    )
    kernel = np.ones(2 * half + 1) / (2 * half + 1)
    return np.column_stack([np.convolve(padded[:, axis], kernel, mode="valid") for axis in range(3)])


def fell_over(result: Result) -> bool:
    """Whether the body ended tipped more than ``FELL_OVER_TILT_DEG`` from upright (on its side or back)."""
    body_up = result.trajectory.transforms(len(result.trajectory.times) - 1)[0, :3, 2]
    return bool(body_up[2] < math.cos(math.radians(FELL_OVER_TILT_DEG)))


def recorded_fitness_text(result: Result) -> str:
    """'fitness +0.017 m' (the result's recorded fitness; 'fell off' when it did), or why there is none."""
    if result.failed:
        return f"failed evaluation ({result.reason})"
    return f"fitness {result.fitness:+.3f} m" + (" · fell off" if result.fell_off else "")


def final_outcome(result: Result) -> str:
    """The end of a walk in words: the recorded fitness, and 'the robot fell over' when it ended tipped."""
    return recorded_fitness_text(result) + (" · the robot fell over" if not result.failed and fell_over(result) else "")


def _caption(result: Result, time_s: float, body_start: np.ndarray, body_now: np.ndarray, speedup: float) -> str:
    top = f"t {time_s:5.1f} s  ({speedup:g}x)"
    if result.failed:
        return f"{top}\nfailed evaluation ({result.reason})"
    fitness = fitness_of(float(body_now[0] - body_start[0]), float(body_now[1] - body_start[1]))
    return f"{top}\nfitness {fitness:+.3f} m"


def frame_captions(result: Result, *, speedup: float = DEFAULT_SPEEDUP, fps: float = DEFAULT_FPS) -> list[str]:
    """Each frame's caption (two lines: time, fitness so far), as ``animation_frames`` would draw it.

    The last frame's second line is ``final_outcome``: the recorded fitness, not one worked out again.
    """
    _check_rates(speedup, fps)
    trajectory = result.trajectory
    body_path = trajectory.positions[:, 0, :]
    captions = [
        _caption(result, float(trajectory.times[sample]), body_path[0], body_path[sample], speedup)
        for sample in frame_sample_indices(trajectory.times, speedup, fps)
    ]
    captions[-1] = f"{captions[-1].split(chr(10))[0]}\n{final_outcome(result)}"
    return captions


def _draw_caption(image: np.ndarray, text: str) -> np.ndarray:
    """White text on a darkened box in the top-left corner (a stroked outline costs 4x as much to draw)."""
    from PIL import Image, ImageDraw

    font = _caption_font(image.shape[0])
    margin = max(2, font.size // 3)
    origin = (margin * 2, margin)
    measure = ImageDraw.Draw(Image.new("RGB", (1, 1)))
    left, top, right, bottom = measure.multiline_textbbox(origin, text, font=font, spacing=margin)
    shaded = image.copy()
    box = shaded[max(0, top - margin) : bottom + margin, max(0, left - margin) : right + margin]
    box >>= 1
    picture = Image.fromarray(shaded)
    ImageDraw.Draw(picture).multiline_text(origin, text, font=font, fill=(255, 255, 255), spacing=margin)
    return np.asarray(picture)


@functools.cache
def _caption_font(image_height: int) -> Any:
    from PIL import ImageFont

    return ImageFont.load_default(size=max(9, round(image_height / 18)))


def iter_animation_frames(
    result: Result,
    design: Design,
    env: Environment | str | None = None,
    *,
    width: int = 320,
    height: int = 240,
    speedup: float = DEFAULT_SPEEDUP,
    fps: float = DEFAULT_FPS,
    caption: bool = True,
    supersample: int | None = None,
    azimuth_deg: float = CAMERA_AZIMUTH_DEG,
    elevation_deg: float = CAMERA_ELEVATION_DEG,
    draw: Callable[[RobotScene], np.ndarray] | None = None,
) -> Iterator[np.ndarray]:
    """The walk as (height, width, 3) uint8 RGB frames, one at a time as they are drawn (the first is out after the
    set-up, before the rest are drawn); ``frame_count(last sample time, speedup, fps)`` of them.

    The checks and the camera's framing run before the first frame is asked for: a bad input raises at the
    call, not at the first ``next``.

    ``env`` defaults to the result's own environment; it must be the one that was simulated.
    ``caption``: draw time and fitness into each frame (else see ``frame_captions``).
    ``supersample``: as for ``render.preview``; ``azimuth_deg``, ``elevation_deg``: where the camera looks from.
    ``draw``: what each frame is, from its posed scene (default ``RobotScene.render``; e.g. its part ids).
    """
    from evorobogami.render.robot_mesh import box_corners
    from evorobogami.render.scene import SUPERSAMPLE, RobotScene, fit_camera, unoccluded_elevation

    _check_rates(speedup, fps)
    morphology = resolve_morphology(design)
    environment = resolve_environment(result.env if env is None else env)
    if environment.name != result.env:
        raise RenderError(f"the result was simulated on '{result.env}', not on '{environment.name}'")
    trajectory = result.trajectory
    if trajectory.positions.shape[1] != len(morphology.parts):
        raise RenderError(
            f"the result has {trajectory.positions.shape[1]} parts but the design builds {len(morphology.parts)}: "
            "animate a result with the design that produced it"
        )
    if len(trajectory.times) > 1 and float(np.diff(trajectory.times).max()) > MAX_SAMPLE_GAP_S:
        raise RenderError(
            "the result's trajectory was not recorded (samples more than 1 s apart): simulate with "
            "record_trajectory=True to animate it"
        )
    samples = frame_sample_indices(trajectory.times, speedup, fps)
    if len(samples) > MAX_FRAMES:
        raise RenderError(f"{len(samples)} frames is too many (at most {MAX_FRAMES}): raise speedup or lower fps")

    aspect = width / height
    body_path = trajectory.positions[:, 0, :]
    camera_path = _smoothed_path(trajectory.times, body_path)
    # The first and the last frame's corners, the last carried back by how far the camera has followed the body:
    # fitting both frames the start and the resting pose (a robot that ends sprawled or tipped is not cut off).
    last = int(samples[-1])
    corners = np.concatenate(
        [
            box_corners(morphology, trajectory.transforms(0)),
            box_corners(morphology, trajectory.transforms(last)) - (camera_path[last] - camera_path[0]),
        ]
    )
    _, distance = fit_camera(corners, azimuth_deg, elevation_deg, aspect, CAMERA_FILL)
    # One elevation for the whole walk, high enough to see every part's centre at every frame: a steady camera.
    part_centres = trajectory.positions[samples].reshape(-1, 3)
    elevation = unoccluded_elevation(environment, part_centres, distance, azimuth_deg, elevation_deg)
    start_target, distance = fit_camera(corners, azimuth_deg, elevation, aspect, CAMERA_FILL)
    # The framed point keeps its offset from the (smoothed) body as the camera follows it.
    offset = start_target - camera_path[0]

    factor = SUPERSAMPLE if supersample is None else supersample
    scene = RobotScene(morphology, environment, width=width, height=height, supersample=factor)
    captions = frame_captions(result, speedup=speedup, fps=fps) if caption else None

    def frames() -> Iterator[np.ndarray]:
        # Each frame takes the shared context for its own drawing only: another thread may draw between two.
        for index, sample in enumerate(samples):
            scene.set_part_transforms(trajectory.transforms(int(sample)))
            scene.aim_camera(camera_path[sample] + offset, distance, azimuth_deg, elevation)
            image = scene.render() if draw is None else draw(scene)
            yield image if captions is None else _draw_caption(image, captions[index])

    return frames()


def animation_frames(
    result: Result,
    design: Design,
    env: Environment | str | None = None,
    **options: Any,
) -> list[np.ndarray]:
    """The walk as (height, width, 3) uint8 RGB frames; ``frame_count(last sample time, speedup, fps)`` of them.

    ``options``: as for ``iter_animation_frames``. The context is held for the whole walk.
    """
    from evorobogami.render.context import offscreen_context

    frames = iter_animation_frames(result, design, env, **options)
    with offscreen_context().held():
        return list(frames)


def gif_bytes(frames: list[np.ndarray], fps: float) -> bytes:
    """Frames as a looping GIF, ``1000 / fps`` ms each, the last held ``FINAL_HOLD_MS``.

    One palette for the whole GIF, taken from ``PALETTE_SAMPLE_FRAMES`` frames
    spread over it: a palette per frame (what imageio's writer does) makes the
    floor shimmer, and quantising against a fixed palette is about 5x faster.
    """
    from PIL import Image

    if not frames:
        raise RenderError("no frames to encode")
    picks = np.linspace(0, len(frames) - 1, min(PALETTE_SAMPLE_FRAMES, len(frames))).round().astype(int)
    palette = Image.fromarray(np.concatenate([frames[i] for i in picks])).quantize(
        colors=255, method=Image.Quantize.MEDIANCUT
    )
    images = [Image.fromarray(frame).quantize(palette=palette, dither=Image.Dither.NONE) for frame in frames]
    frame_ms = round(1000.0 / fps)
    durations = [frame_ms] * (len(images) - 1) + [max(frame_ms, FINAL_HOLD_MS)]
    buffer = io.BytesIO()
    images[0].save(buffer, format="GIF", save_all=True, append_images=images[1:], duration=durations, loop=0)
    return buffer.getvalue()


def animate(
    result: Result,
    design: Design,
    env: Environment | str | None = None,
    *,
    width: int = 320,
    height: int = 240,
    speedup: float = DEFAULT_SPEEDUP,
    fps: float = DEFAULT_FPS,
) -> bytes:
    """The walk as GIF bytes (see ``animation_frames``)."""
    frames = animation_frames(result, design, env, width=width, height=height, speedup=speedup, fps=fps)
    return gif_bytes(frames, fps)


def save_animation(
    result: Result,
    design: Design,
    env: Environment | str | None,
    path: str | Path,
    *,
    width: int = 320,
    height: int = 240,
    speedup: float = DEFAULT_SPEEDUP,
    fps: float = DEFAULT_FPS,
) -> Path:
    """Write the walk GIF to ``path`` (which should end in .gif); returns the path."""
    data = animate(result, design, env, width=width, height=height, speedup=speedup, fps=fps)
    return write_output(path, data)
