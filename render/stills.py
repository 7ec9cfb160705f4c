"""Still pictures: a three-quarter preview of a design standing at its start pose.

The camera looks from the robot's front-left (where the red leg is) and
above (higher where the terrain would hide a part), framed on the robot's
projected bounding box so that the robot spans ``PREVIEW_FILL`` of the view's
width or height, whichever binds: at a terminal's few pixels every pixel
spent on floor is one not spent on a leg. Without an environment the robot
stands on the flat Ground.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from evorobogami.sim.design import Design
from evorobogami.sim.environments import Environment, load_environment
from evorobogami.sim.morphology import Morphology, build_morphology

if TYPE_CHECKING:
    from evorobogami.render.scene import RobotScene

PREVIEW_AZIMUTH_DEG = 45.0
PREVIEW_ELEVATION_DEG = 35.0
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
) -> RobotScene:
    """The preview's scene, posed and framed, not yet drawn (``preview`` draws it)."""
    from evorobogami.render.robot_mesh import box_corners
    from evorobogami.render.scene import SUPERSAMPLE, RobotScene, fit_camera, unoccluded_elevation
    from evorobogami.sim.simulate import rest_pose_transforms

    morphology = resolve_morphology(design)
    environment = resolve_environment(env)
    factor = SUPERSAMPLE if supersample is None else supersample
    scene = RobotScene(morphology, environment, width=width, height=height, supersample=factor)
    transforms = rest_pose_transforms(morphology, environment)
    scene.set_part_transforms(transforms)
    corners = box_corners(morphology, transforms)
    aspect = width / height
    target, distance = fit_camera(corners, PREVIEW_AZIMUTH_DEG, PREVIEW_ELEVATION_DEG, aspect, PREVIEW_FILL)
    elevation = unoccluded_elevation(environment, corners, distance, PREVIEW_AZIMUTH_DEG, PREVIEW_ELEVATION_DEG)
    if elevation != PREVIEW_ELEVATION_DEG:
        target, distance = fit_camera(corners, PREVIEW_AZIMUTH_DEG, elevation, aspect, PREVIEW_FILL)
    scene.aim_camera(target, distance, PREVIEW_AZIMUTH_DEG, elevation)
    return scene


def preview(
    design: Design | Morphology,
    *,
    env: Environment | str | None = None,
    width: int = 320,
    height: int = 240,
    supersample: int | None = None,
) -> np.ndarray:
    """(height, width, 3) uint8 RGB: the design at its start pose on ``env`` (default: flat ground).

    ``supersample``: draw at this many times the size and average (default ``scene.SUPERSAMPLE``); a
    terminal picture of a few dozen pixels is drawn at 4x so thin legs keep their share of colour.
    """
    return preview_scene(design, env=env, width=width, height=height, supersample=supersample).render()


def preview_png_bytes(
    design: Design | Morphology, *, env: Environment | str | None = None, width: int = 320, height: int = 240
) -> bytes:
    """``preview`` encoded as PNG."""
    return png_bytes(preview(design, env=env, width=width, height=height))


def warm_up() -> None:
    """Create the offscreen context and compile its shaders now (about 0.5 s), so the first real preview is fast.

    Worth calling once from a worker thread when an app starts.
    """
    from evorobogami.sim.design import neutral_design

    preview(neutral_design(), width=16, height=16)


def png_bytes(image: np.ndarray) -> bytes:
    import imageio.v3 as iio

    return bytes(iio.imwrite("<bytes>", image, extension=".png"))
