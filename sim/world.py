"""DART worlds: a function builds the robot skeleton, another the terrain, a third the world.

Choices (measured, see README "Simulation choices"):
- Collision detector: ODE. DART's own detector ignores meshes, and Bullet rests
  about 5 mm high at this scale (its collision margin); ODE and FCL collide with
  the terrain mesh at the right height. Neither is faster everywhere (FCL on
  Sine, ODE on Valley and Practice); over the three task environments ODE is
  4% faster in total (`evorobogami bench --physics`, figures in the README).
- Constraint solver: DART's default boxed LCP solver (Dantzig, PGS fallback).
  Promoting PGS to primary (tried: dartpy exposes no solver constructors, only
  the fallback object) stepped 4-6x slower and changed the gait's outcome.
- Flat ground is a box (the same solid ``Environment.mesh()`` gives the
  renderer); every other terrain is that mesh, loaded through DART's URDF loader
  with a fixed root joint, the one way dartpy builds a mesh shape from a file.
- Joints are SERVO actuators: DART enforces the commanded joint velocity as a
  constraint whose impulse is bounded by the torque limit, which is the implicit
  form of the paper's velocity loop and stays stable at dt = 0.005 s with 10 g
  links, where an explicit torque PI loop blows up.
- The robot's parts do not collide with one another (the gait never folds a
  leg into the body; self-collision would only cost time).
"""

from __future__ import annotations

import hashlib
import tempfile
from pathlib import Path

import dartpy as dart
import numpy as np
from evorobogami.sim.environments import BLOCK_DEPTH_M, Environment
from evorobogami.sim.errors import SimulationError
from evorobogami.sim.morphology import Morphology

from evorobogami.files import atomic_write_bytes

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


def _terrain_mesh_file(env: Environment) -> Path:
    """The environment's mesh as an STL in a cache folder (written once, atomically)."""
    data = env.mesh().export(file_type="stl")
    digest = hashlib.sha256(data).hexdigest()[:16]
    folder = Path(tempfile.gettempdir()) / "evorobogami-terrain"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{env.name}-{digest}.stl"
    if not path.exists():
        atomic_write_bytes(path, data)
    return path


def build_terrain(env: Environment) -> dart.dynamics.Skeleton:
    if env.kind == "flat":
        terrain = dart.dynamics.Skeleton("terrain")
        joint, body = terrain.createWeldJointAndBodyNodePair()
        joint.setTransformFromParentBodyNode(_translation((0.0, 0.0, -BLOCK_DEPTH_M / 2)))
        _add_box(body, np.array([env.length_m, env.width_m, BLOCK_DEPTH_M]), None)
        terrain.setMobile(False)
        return terrain
    mesh_path = _terrain_mesh_file(env)
    urdf = f"""<?xml version="1.0"?>
<robot name="terrain">
  <link name="terrain">
    <visual><geometry><mesh filename="file://{mesh_path}"/></geometry></visual>
    <collision><geometry><mesh filename="file://{mesh_path}"/></geometry></collision>
  </link>
</robot>"""
    loader = dart.utils.DartLoader()
    options = dart.utils.DartLoaderOptions()
    options.mDefaultRootJointType = dart.utils.DartLoaderRootJointType.FIXED
    loader.setOptions(options)
    terrain = loader.parseSkeletonString(urdf, dart.common.Uri(f"file://{mesh_path.parent}/"))
    if terrain is None:
        raise SimulationError(f"DART could not load the terrain mesh {mesh_path}")
    for node in terrain.getBodyNode(0).getShapeNodes():
        dynamics = node.getDynamicsAspect() or node.createDynamicsAspect()
        dynamics.setFrictionCoeff(FRICTION)
        dynamics.setRestitutionCoeff(RESTITUTION)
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
