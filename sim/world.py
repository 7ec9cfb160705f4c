"""DART worlds: a function builds the robot skeleton, another the terrain, a third the world.

Choices (measured, see docs/simulation.md):
- Collision detector: ODE. DART's own detector ignores meshes, and Bullet rests
  about 5 mm high at this scale (its collision margin); ODE and FCL collide with
  the terrain mesh at the right height. Neither is faster everywhere (FCL on
  Sine, ODE on Valley and Practice); over the three task environments ODE is
  4% faster in total (`evorobogami bench --physics`, figures in docs/benchmarks.md).
- Constraint solver: DART's default boxed LCP solver (Dantzig, PGS fallback).
  Promoting PGS to primary (tried: dartpy exposes no solver constructors, only
  the fallback object) stepped 4-6x slower and changed the gait's outcome.
- A terrain made of planes is its ``Environment.boxes()`` (Ground, Valley:
  ODE's box-box test is far cheaper than its trimesh test, and the Valley's
  contacts fall from about 9 to 4 a step); a smooth one (and the Sine, whose 52
  slabs cost more in the broad phase than they save) is ``Environment.mesh()``,
  loaded once per process through DART's URDF loader from a private temporary
  folder, the one way dartpy builds a mesh shape (from a file). Either way the
  renderer draws ``Environment.mesh()``, the same solid.
- Contact limits per pair and in total stay at DART's defaults: dartpy 6.20's
  ``getCollisionOption()`` returns a copy, so they cannot be set from Python.
- Joints are SERVO actuators: DART enforces the commanded joint velocity as a
  constraint whose impulse is bounded by the torque limit, which is the implicit
  form of the paper's velocity loop and stays stable at dt = 0.005 s with 10 g
  links, where an explicit torque PI loop blows up.
- The robot's parts do not collide with one another (the gait never folds a
  leg into the body; self-collision would only cost time).
"""

from __future__ import annotations

import functools
import tempfile
from pathlib import Path

import dartpy as dart
import numpy as np

from evorobogami.sim.environments import Environment
from evorobogami.sim.errors import SimulationError
from evorobogami.sim.morphology import Morphology

JOINT_TORQUE_LIMIT_NM = 2.0  # about a 20 kg.cm hobby servo; the heaviest body on 2 legs sags but stays up
FRICTION = 2.0  # the reference's Chrono ground friction (1.9-2.0)
RESTITUTION = 0.01
GRAVITY = (0.0, 0.0, -9.81)


def _translation(offset: tuple[float, float, float] | np.ndarray) -> np.ndarray:
    transform = np.eye(4)
    transform[:3, 3] = offset
    return transform


def _add_box(body: dart.dynamics.BodyNode, size: np.ndarray, mass: float | None) -> None:
    shape = dart.dynamics.BoxShape(size)
    node = body.createShapeNode(shape)
    node.createVisualAspect()
    node.createCollisionAspect()
    dynamics = node.createDynamicsAspect()
    dynamics.setFrictionCoeff(FRICTION)
    dynamics.setRestitutionCoeff(RESTITUTION)
    if mass is not None:
        inertia = dart.dynamics.Inertia()
        inertia.setMass(mass)
        inertia.setMoment(shape.computeInertia(mass))
        body.setInertia(inertia)


def build_robot(morphology: Morphology) -> dart.dynamics.Skeleton:
    """The robot: a free-floating body and one revolute (about +y) servo per link."""
    skeleton = dart.dynamics.Skeleton("robot")
    bodies: list[dart.dynamics.BodyNode] = []
    for part in morphology.parts:
        if part.parent < 0:
            properties = dart.dynamics.FreeJointProperties()
            properties.mName = "root"
            _, body = skeleton.createFreeJointAndBodyNodePair(None, properties)
        else:
            properties = dart.dynamics.RevoluteJointProperties()
            properties.mName = f"joint_{part.name}"
            properties.mAxis = np.array([0.0, 1.0, 0.0])
            properties.mT_ParentBodyToJoint = _translation(part.joint_in_parent_m)
            properties.mT_ChildBodyToJoint = _translation((0.0, 0.0, part.size_m[2] / 2))
            joint, body = skeleton.createRevoluteJointAndBodyNodePair(bodies[part.parent], properties)
            joint.setActuatorType(dart.dynamics.ActuatorType.SERVO)
            joint.setForceUpperLimit(0, JOINT_TORQUE_LIMIT_NM)
            joint.setForceLowerLimit(0, -JOINT_TORQUE_LIMIT_NM)
        body.setName(part.name)
        _add_box(body, np.asarray(part.size_m), part.mass_kg)
        bodies.append(body)
    skeleton.disableSelfCollisionCheck()
    return skeleton


def _add_terrain_shape(body: dart.dynamics.BodyNode, shape: dart.dynamics.Shape, transform: np.ndarray) -> None:
    node = body.createShapeNode(shape)
    node.setRelativeTransform(_isometry(transform))
    node.createVisualAspect()
    node.createCollisionAspect()
    dynamics = node.createDynamicsAspect()
    dynamics.setFrictionCoeff(FRICTION)
    dynamics.setRestitutionCoeff(RESTITUTION)


def _isometry(transform: np.ndarray) -> dart.math.Isometry3:
    isometry = dart.math.Isometry3()
    isometry.set_rotation(np.asarray(transform[:3, :3]))
    isometry.set_translation(np.asarray(transform[:3, 3]))
    return isometry


@functools.cache
def _terrain_mesh_shape(environment: Environment) -> dart.dynamics.Shape:
    """A smooth terrain's mesh as a DART shape, loaded once per process.

    dartpy builds a mesh shape only from a file, so the STL is written into a
    folder of this process's own (``tempfile.mkdtemp``: a fresh name, mode
    0700), loaded, and the folder removed at once. Nothing is read from a
    path that another user could have written, and nothing is left behind.
    """
    data = environment.mesh().export(file_type="stl")
    assert isinstance(data, bytes)  # binary STL (trimesh types any export as bytes, str or dict)
    with tempfile.TemporaryDirectory(prefix="evorobogami-terrain-") as folder:
        mesh_path = Path(folder) / f"{environment.name}.stl"
        with open(mesh_path, "xb") as stream:
            stream.write(data)
        urdf = f"""<?xml version="1.0"?>
<robot name="terrain">
  <link name="terrain">
    <collision><geometry><mesh filename="file://{mesh_path}"/></geometry></collision>
  </link>
</robot>"""
        loader = dart.utils.DartLoader()
        options = dart.utils.DartLoaderOptions()
        options.mDefaultRootJointType = dart.utils.DartLoaderRootJointType.FIXED
        loader.setOptions(options)
        loaded = loader.parseSkeletonString(urdf, dart.common.Uri(f"file://{folder}/"))
    nodes = loaded.getBodyNode(0).getShapeNodes() if loaded is not None else []
    if not nodes:
        raise SimulationError(f"DART could not load the {environment.name} terrain's mesh")
    return nodes[0].getShape()


def build_terrain(environment: Environment) -> dart.dynamics.Skeleton:
    """A fixed skeleton holding the terrain: its boxes, or (smooth terrain) its mesh."""
    terrain = dart.dynamics.Skeleton("terrain")
    _, body = terrain.createWeldJointAndBodyNodePair()
    boxes = environment.boxes()
    if boxes is None:
        _add_terrain_shape(body, _terrain_mesh_shape(environment), np.eye(4))
    else:
        for box in boxes:
            _add_terrain_shape(body, dart.dynamics.BoxShape(np.asarray(box.size_m)), box.transform)
    terrain.setMobile(False)
    return terrain


COLLISION_DETECTORS = {
    "ode": dart.collision.OdeCollisionDetector,
    "fcl": dart.collision.FCLCollisionDetector,
}
DEFAULT_DETECTOR = "ode"


def build_world(
    robot: dart.dynamics.Skeleton,
    terrain: dart.dynamics.Skeleton,
    *,
    dt: float,
    detector: str = DEFAULT_DETECTOR,
) -> dart.simulation.World:
    world = dart.simulation.World()
    world.setTimeStep(dt)
    world.setGravity(np.asarray(GRAVITY))
    solver = world.getConstraintSolver()
    solver.setCollisionDetector(COLLISION_DETECTORS[detector]())
    world.addSkeleton(terrain)
    world.addSkeleton(robot)
    return world
