"""Still pictures: a three-quarter preview of a design standing at its start pose.

The camera looks from the robot's front-left (where the red leg is) and a
little above (higher where the terrain would hide a part), framing the whole
robot. Without an environment the robot stands on the flat Ground.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from evorobogami.sim.design import Design
from evorobogami.sim.environments import Environment, load_environment
from evorobogami.sim.morphology import Morphology, build_morphology

if TYPE_CHECKING:
    from evorobogami.render.scene import RobotScene

PREVIEW_AZIMUTH_DEG = 40.0
PREVIEW_ELEVATION_DEG = 28.0
PREVIEW_MARGIN = 1.05
DEFAULT_ENVIRONMENT = "ground"


def resolve_environment(env: Environment | str | None) -> Environment:
    """An environment from its name; None is the flat ground."""
    if env is None:
        return load_environment(DEFAULT_ENVIRONMENT)
    return load_environment(env) if isinstance(env, str) else env


def resolve_morphology(design: Design | Morphology) -> Morphology:
    return design if isinstance(design, Morphology) else build_morphology(design)


def preview_scene(
    design: Design | Morphology, *, env: Environment | str | None = None, width: int = 320, height: int = 240
) -> RobotScene:
    """The preview's scene, posed and framed, not yet drawn (``preview`` draws it)."""
    from evorobogami.render.robot_mesh import box_corners
    from evorobogami.render.scene import RobotScene, framing_distance, unoccluded_elevation
    from evorobogami.sim.simulate import rest_pose_transforms

    morphology = resolve_morphology(design)
    environment = resolve_environment(env)
    scene = RobotScene(morphology, environment, width=width, height=height)
    transforms = rest_pose_transforms(morphology, environment)
    scene.set_part_transforms(transforms)
    corners = box_corners(morphology, transforms)
    target = (corners.min(axis=0) + corners.max(axis=0)) / 2
    radius = float(np.linalg.norm(corners - target, axis=1).max())
    distance = framing_distance(radius, width / height) * PREVIEW_MARGIN
    elevation = unoccluded_elevation(environment, corners, distance, PREVIEW_AZIMUTH_DEG, PREVIEW_ELEVATION_DEG)
    scene.aim_camera(target, distance, PREVIEW_AZIMUTH_DEG, elevation)
    return scene


def preview(
    design: Design | Morphology, *, env: Environment | str | None = None, width: int = 320, height: int = 240
) -> np.ndarray:
    """(height, width, 3) uint8 RGB: the design at its start pose on ``env`` (default: flat ground)."""
    return preview_scene(design, env=env, width=width, height=height).render()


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
