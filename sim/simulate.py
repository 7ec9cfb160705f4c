"""``simulate(design, env) -> Result``: one 30 s walk and its fitness.

Fitness (the paper's equation) f = dx - 0.5 |dy| of the body's centre between
the start and the end of the run. A run ends early when the body falls off an
edge (its centre drops ``FALL_DEPTH_M`` below the lowest point of the terrain's
surface; fitness is taken there, no extra penalty) or when the state stops
being finite or explodes (a failed evaluation: ``failed`` is true, fitness NaN,
``reason`` says why). The same design and environment give the same result to
the last bit in the same install: DART steps single-threaded and nothing here
is random.
"""

from __future__ import annotations

import io
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim.design import Design
from sim.environments import Environment, load_environment
from sim.gait import GaitController
from sim.morphology import Morphology, build_morphology
from sim.world import build_robot, build_terrain, build_world

DURATION_S = 30.0
TIME_STEP_S = 0.005
SAMPLE_EVERY_STEPS = 10  # trajectory at 20 Hz, plenty for a GIF shown sped up
START_CLEARANCE_M = 0.02
FALL_DEPTH_M = 0.10
EXPLODED_SPEED_M_S = 50.0

REASON_COMPLETED = "completed"
REASON_FELL_OFF = "fell_off"
REASON_UNSTABLE = "unstable"


@dataclass
class Trajectory:
    """Poses of every part, sampled over the run.

    times: (T,) s. positions: (T, P, 3) m, world frame. quaternions: (T, P, 4)
    as (w, x, y, z). Part p is ``Morphology.parts[p]``.
    """

    times: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray
    part_names: tuple[str, ...]

    def transforms(self, sample: int) -> np.ndarray:
        """(P, 4, 4) world transforms of every part at one sample."""
        return _pose_matrices(self.positions[sample], self.quaternions[sample])

    def to_npz_bytes(self) -> bytes:
        buffer = io.BytesIO()
        np.savez_compressed(
            buffer, times=self.times, positions=self.positions, quaternions=self.quaternions,
            part_names=np.array(self.part_names),
        )
        return buffer.getvalue()

    @staticmethod
    def from_npz_bytes(data: bytes) -> Trajectory:
        with np.load(io.BytesIO(data)) as arrays:
            return Trajectory(
                times=arrays["times"], positions=arrays["positions"], quaternions=arrays["quaternions"],
                part_names=tuple(str(name) for name in arrays["part_names"]),
            )


@dataclass
class Result:
    env: str
    fitness: float
    dx: float
    dy: float
    fell_off: bool
    failed: bool
    reason: str
    sim_seconds: float
    wall_seconds: float
    trajectory: Trajectory = field(repr=False)

    def summary(self) -> dict[str, Any]:
        """JSON-ready fields (no trajectory); NaN becomes null."""
        def finite(value: float) -> float | None:
            return value if math.isfinite(value) else None

        return {
            "env": self.env,
            "fitness": finite(self.fitness),
            "dx": finite(self.dx),
            "dy": finite(self.dy),
            "fell_off": self.fell_off,
            "failed": self.failed,
            "reason": self.reason,
            "sim_seconds": self.sim_seconds,
            "wall_seconds": self.wall_seconds,
        }


def fitness_of(dx: float, dy: float) -> float:
    """The paper's fitness: forward displacement minus half the sideways drift."""
    return dx - 0.5 * abs(dy)


def _pose_matrices(positions: np.ndarray, quaternions: np.ndarray) -> np.ndarray:
    w, x, y, z = (quaternions[:, i] for i in range(4))
    matrices = np.zeros((len(positions), 4, 4))
    matrices[:, 0, 0] = 1 - 2 * (y * y + z * z)
    matrices[:, 0, 1] = 2 * (x * y - z * w)
    matrices[:, 0, 2] = 2 * (x * z + y * w)
    matrices[:, 1, 0] = 2 * (x * y + z * w)
    matrices[:, 1, 1] = 1 - 2 * (x * x + z * z)
    matrices[:, 1, 2] = 2 * (y * z - x * w)
    matrices[:, 2, 0] = 2 * (x * z - y * w)
    matrices[:, 2, 1] = 2 * (y * z + x * w)
    matrices[:, 2, 2] = 1 - 2 * (x * x + y * y)
    matrices[:, :3, 3] = positions
    matrices[:, 3, 3] = 1.0
    return matrices


def _quaternion_from_matrix(rotation: np.ndarray) -> np.ndarray:
    """(w, x, y, z) of a rotation matrix (Shepperd's method, w >= 0)."""
    m = rotation
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = math.sqrt(trace + 1.0) * 2
        q = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = ((m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s)
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = ((m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s)
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = ((m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s)
    quaternion = np.array(q)
    return quaternion if quaternion[0] >= 0 else -quaternion


def start_height(morphology: Morphology, env: Environment) -> float:
    """Body-centre height at which the lowest point of the robot is 2 cm above the terrain.

    With legs straight down on flat ground this is the paper's rule (the foot of
    the longest leg 2 cm above the terrain under it); on uneven terrain it also
    keeps every other part clear of the surface at the start.
    """
    start_x, start_y = env.start_xy_m
    needed = -math.inf
    grid = np.array([-0.5, 0.0, 0.5])
    for part in morphology.parts:
        cx, cy, cz = part.rest_center_m
        sx, sy, sz = part.size_m
        xs, ys = np.meshgrid(start_x + cx + grid * sx, start_y + cy + grid * sy)
        surface = env.height_at(xs, ys)
        needed = max(needed, float((surface - (cz - sz / 2)).max()))
    return needed + START_CLEARANCE_M


def rest_pose_transforms(morphology: Morphology, env: Environment | None = None) -> np.ndarray:
    """(P, 4, 4) world transforms of the parts at the start pose (legs straight down).

    Without an environment, the body centre is at the origin.
    """
    offset = np.zeros(3)
    if env is not None:
        offset = np.array([env.start_xy_m[0], env.start_xy_m[1], start_height(morphology, env)])
    transforms = np.tile(np.eye(4), (len(morphology.parts), 1, 1))
    transforms[:, :3, 3] = np.asarray([part.rest_center_m for part in morphology.parts]) + offset
    return transforms


def simulate(
    design: Design | Morphology,
    env: Environment | str,
    *,
    duration_s: float = DURATION_S,
    dt: float = TIME_STEP_S,
    sample_every: int = SAMPLE_EVERY_STEPS,
) -> Result:
    """Walk ``design`` on ``env`` for ``duration_s`` of simulated time."""
    wall_start = time.perf_counter()
    morphology = design if isinstance(design, Morphology) else build_morphology(design)
    environment = load_environment(env) if isinstance(env, str) else env
    robot = build_robot(morphology)
    world = build_world(robot, build_terrain(environment), dt=dt)
    start = np.array([*environment.start_xy_m, start_height(morphology, environment)])
    positions = robot.getPositions()
    positions[3:6] = start
    robot.setPositions(positions)

    controller = GaitController(morphology)
    bodies = [robot.getBodyNode(i) for i in range(robot.getNumBodyNodes())]
    fall_height = environment.lowest_surface_m - FALL_DEPTH_M
    total_steps = round(duration_s / dt)
    commands = np.zeros(robot.getNumDofs())
    times: list[float] = []
    sampled_positions: list[np.ndarray] = []
    sampled_quaternions: list[np.ndarray] = []

    def record(t: float) -> None:
        frames = [body.getWorldTransform().matrix() for body in bodies]
        times.append(t)
        sampled_positions.append(np.array([frame[:3, 3] for frame in frames]))
        sampled_quaternions.append(np.array([_quaternion_from_matrix(frame[:3, :3]) for frame in frames]))

    record(0.0)
    reason = REASON_COMPLETED
    step = 0
    while step < total_steps:
        state = robot.getPositions()
        commands[6:] = controller.command(step * dt, state[6:])
        robot.setCommands(commands)
        world.step()
        step += 1
        if step % sample_every == 0 or step == total_steps:
            state = robot.getPositions()
            speed = float(np.abs(robot.getVelocities()).max())
            if not (np.all(np.isfinite(state)) and speed < EXPLODED_SPEED_M_S):
                reason = REASON_UNSTABLE
                break
            record(step * dt)
            if state[5] < fall_height:
                reason = REASON_FELL_OFF
                break

    end = robot.getPositions()[3:6]
    dx, dy = float(end[0] - start[0]), float(end[1] - start[1])
    failed = reason == REASON_UNSTABLE
    trajectory = Trajectory(
        times=np.asarray(times),
        positions=np.asarray(sampled_positions),
        quaternions=np.asarray(sampled_quaternions),
        part_names=tuple(part.name for part in morphology.parts),
    )
    return Result(
        env=environment.name,
        fitness=math.nan if failed else fitness_of(dx, dy),
        dx=math.nan if failed else dx,
        dy=math.nan if failed else dy,
        fell_off=reason == REASON_FELL_OFF,
        failed=failed,
        reason=reason,
        sim_seconds=step * dt,
        wall_seconds=time.perf_counter() - wall_start,
        trajectory=trajectory,
    )
