"""Still pictures: a preview of a design standing at its start pose.

The camera looks from the robot's front, turned 20 degrees to its left (where
the red leg is), from above, at the elevation among ``PREVIEW_ELEVATIONS_DEG``
from which the design's least visible leg (or the highlighted part, if it
shows less) shows most (raised further where the terrain would hide a part). A leg can hide behind the body: from the
three-quarter view used before (45 degrees round, 35 up) one of the neutral
robot's 4 legs and two of a 6-leg robot's 6 were hidden, while the tutorial's
long thin legs need a low camera and the neutral robot's short wide ones a
high one. Which part each pixel shows (``RobotScene.render_part_ids``, a
small picture per candidate) decides, so every leg of a design is in view.
``azimuth_deg`` turns the view; an explicit ``elevation_deg`` (a view from
above) skips the choice. The preview is framed on the robot's projected
bounding box so that the robot spans ``PREVIEW_FILL`` of the view's width or
height, whichever binds: at a terminal's few pixels every pixel spent on
floor is one not spent on a leg. Without an environment the robot stands on
the flat Ground.
"""

from __future__ import annotations

from collections.abc import Collection
from typing import TYPE_CHECKING

import numpy as np

from evorobogami.sim.design import Design
from evorobogami.sim.environments import Environment, load_environment
from evorobogami.sim.morphology import Morphology, build_morphology

if TYPE_CHECKING:
    from evorobogami.render.scene import RobotScene

PREVIEW_AZIMUTH_DEG = 20.0
# Tried in this order; the first of those that show the least visible leg best wins (so a tie goes high).
PREVIEW_ELEVATIONS_DEG = (55.0, 65.0, 45.0, 35.0, 25.0)
# The width in pixels of the pictures of part ids the elevation is chosen with (a few ms each).
CHOICE_WIDTH_PX = 48
TOP_VIEW_ELEVATION_DEG = 89.0  # straight down the camera's up vector is undefined: just short of it
PREVIEW_FILL = 0.96
DEFAULT_ENVIRONMENT = "ground"


def resolve_environment(env: Environment | str | None) -> Environment:
    """An environment from its name; None is the flat ground."""
    if env is None:
        return load_environment(DEFAULT_ENVIRONMENT)
    return load_environment(env) if isinstance(env, str) else env


def resolve_morphology(design: Design | Morphology) -> Morphology:
    return design if isinstance(design, Morphology) else build_morphology(design)


def preview_scene(
    design: Design | Morphology,
    *,
    env: Environment | str | None = None,
    width: int = 320,
    height: int = 240,
    supersample: int | None = None,
    highlight: Collection[int] = (),
    azimuth_deg: float = PREVIEW_AZIMUTH_DEG,
    elevation_deg: float | None = None,
) -> RobotScene:
    """The preview's scene, posed and framed, not yet drawn (``preview`` draws it).

    ``highlight``: indices of the parts to draw in the highlight colour (``Morphology.parts_at``).
    ``azimuth_deg``, ``elevation_deg``: where the camera looks from (raised where the terrain would hide a part);
    no elevation: the one of ``PREVIEW_ELEVATIONS_DEG`` that shows every leg best.
    """
    from evorobogami.render.robot_mesh import box_corners
    from evorobogami.render.scene import SUPERSAMPLE, RobotScene, fit_camera, unoccluded_elevation
    from evorobogami.sim.simulation import rest_pose_transforms

    morphology = resolve_morphology(design)
    environment = resolve_environment(env)
    factor = SUPERSAMPLE if supersample is None else supersample
    scene = RobotScene(morphology, environment, width=width, height=height, supersample=factor)
    scene.set_highlight(highlight)
    transforms = rest_pose_transforms(morphology, environment)
    scene.set_part_transforms(transforms)
    corners = box_corners(morphology, transforms)
    aspect = width / height

    def aim(elevation_deg: float) -> None:
        target, distance = fit_camera(corners, azimuth_deg, elevation_deg, aspect, PREVIEW_FILL)
        elevation = unoccluded_elevation(environment, corners, distance, azimuth_deg, elevation_deg)
        if elevation != elevation_deg:
            target, distance = fit_camera(corners, azimuth_deg, elevation, aspect, PREVIEW_FILL)
        scene.aim_camera(target, distance, azimuth_deg, elevation)

    if elevation_deg is None:
        small = (CHOICE_WIDTH_PX, max(1, round(CHOICE_WIDTH_PX / aspect)))
        # Every leg, and the highlighted part (a link can hide under the one above it when seen from high up).
        groups = [morphology.joint_parts(leg) for leg in range(morphology.design.num_legs)]
        if highlight:
            groups.append(list(highlight))

        def least_visible(elevation_deg: float) -> int:
            aim(elevation_deg)
            ids = scene.render_part_ids(*small)
            return min(int(np.isin(ids, parts).sum()) for parts in groups)

        elevation_deg = max(PREVIEW_ELEVATIONS_DEG, key=least_visible)
    aim(elevation_deg)
    return scene


def preview(
    design: Design | Morphology,
    *,
    env: Environment | str | None = None,
    width: int = 320,
    height: int = 240,
    supersample: int | None = None,
    highlight: Collection[int] = (),
    azimuth_deg: float = PREVIEW_AZIMUTH_DEG,
    elevation_deg: float | None = None,
) -> np.ndarray:
    """(height, width, 3) uint8 RGB: the design at its start pose on ``env`` (default: flat ground).

    ``supersample``: draw at this many times the size and average (default ``scene.SUPERSAMPLE``); a
    terminal picture of a few dozen pixels is drawn at 4x so thin legs keep their share of colour.
    ``highlight``, ``azimuth_deg``, ``elevation_deg``: as for ``preview_scene``.
    """
    scene = preview_scene(
        design, env=env, width=width, height=height, supersample=supersample, highlight=highlight,
        azimuth_deg=azimuth_deg, elevation_deg=elevation_deg,
    )
    return scene.render()


def preview_png_bytes(
    design: Design | Morphology,
    *,
    env: Environment | str | None = None,
    width: int = 320,
    height: int = 240,
    highlight: Collection[int] = (),
) -> bytes:
    """``preview`` encoded as PNG."""
    return png_bytes(preview(design, env=env, width=width, height=height, highlight=highlight))


def warm_up() -> None:
    """Create the offscreen context and compile its shaders now (about 0.5 s), so the first real preview is fast.

    Worth calling once from a worker thread when an app starts.
    """
    from evorobogami.sim.design import neutral_design

    preview(neutral_design(), width=16, height=16)


def png_bytes(image: np.ndarray) -> bytes:
    import imageio.v3 as iio

    return bytes(iio.imwrite("<bytes>", image, extension=".png"))
