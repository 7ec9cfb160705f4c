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

import numpy as np
from scipy.spatial.transform import Rotation

from evorobogami.sim.design import Design
from evorobogami.sim.environments import Environment, load_environment
from evorobogami.sim.gait import GaitController
from evorobogami.sim.morphology import Morphology, build_morphology
from evorobogami.sim.summary import EndReason, EndsByReason, ResultSummary
from evorobogami.sim.world import build_robot, build_terrain, build_world

DURATION_S = 30.0
TIME_STEP_S = 0.005
SAMPLE_EVERY_STEPS = 20  # trajectory at 10 Hz: a GIF of 30 s shown 3x faster needs about 3.3 Hz
START_CLEARANCE_M = 0.02
FALL_DEPTH_M = 0.10
EXPLODED_SPEED_M_S = 50.0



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
class Result(EndsByReason):
    """One walk's outcome.

    ``fitness`` (m) is ``dx - 0.5 * abs(dy)``, the body centre's forward and
    sideways displacement (m); NaN when ``failed`` (the state stopped being
    finite or exploded). ``fell_off``: the body fell off an edge and the run
    ended there. ``reason`` says which of these it was (``EndReason``).
    ``sim_seconds`` of simulated time took ``wall_seconds``.
    ``trajectory`` holds the poses of every part (only the first and last
    with ``record_trajectory=False``).
    """

    env: str
    fitness: float
    dx: float
    dy: float
    reason: EndReason
    sim_seconds: float
    wall_seconds: float
    trajectory: Trajectory = field(repr=False)

    def summary(self) -> ResultSummary:
        """The result without its trajectory, as it crosses package boundaries (NaN becomes None)."""
        return ResultSummary.of(self)


def fitness_of(dx: float, dy: float) -> float:
    """The paper's fitness: forward displacement minus half the sideways drift."""
    return dx - 0.5 * abs(dy)


def _pose_matrices(positions: np.ndarray, quaternions: np.ndarray) -> np.ndarray:
    matrices = np.tile(np.eye(4), (len(positions), 1, 1))
    matrices[:, :3, :3] = Rotation.from_quat(quaternions, scalar_first=True).as_matrix()
    matrices[:, :3, 3] = positions
    return matrices


def _quaternions_from_matrices(rotations: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions (w, x, y, z), w >= 0, of (..., 3, 3) rotation matrices."""
    flat: np.ndarray = Rotation.from_matrix(rotations.reshape(-1, 3, 3)).as_quat(canonical=True, scalar_first=True)
    return flat.reshape((*rotations.shape[:-2], 4))


def start_height(morphology: Morphology, environment: Environment) -> float:
    """Body-centre height at which the lowest point of the robot is 2 cm above the terrain.

    With legs straight down on flat ground this is the paper's rule (the foot of
    the longest leg 2 cm above the terrain under it); on uneven terrain it also
    keeps every other part clear of the surface at the start.
    """
    start_x, start_y = environment.start_xy_m
    needed = -math.inf
    grid = np.array([-0.5, 0.0, 0.5])
    for part in morphology.parts:
        cx, cy, cz = part.rest_center_m
        sx, sy, sz = part.size_m
        xs, ys = np.meshgrid(start_x + cx + grid * sx, start_y + cy + grid * sy)
        surface = environment.height_at(xs, ys)
        needed = max(needed, float((surface - (cz - sz / 2)).max()))
    return needed + START_CLEARANCE_M


def rest_pose_transforms(morphology: Morphology, environment: Environment | None = None) -> np.ndarray:
    """(P, 4, 4) world transforms of the parts at the start pose (legs straight down).

    Without an environment, the body centre is at the origin.
    """
    offset = np.zeros(3)
    if environment is not None:
        offset = np.array([environment.start_xy_m[0], environment.start_xy_m[1], start_height(morphology, environment)])
    transforms = np.tile(np.eye(4), (len(morphology.parts), 1, 1))
    transforms[:, :3, 3] = np.asarray([part.rest_center_m for part in morphology.parts]) + offset
    return transforms


class Walk:
    """One run in progress: the world, the controller and the trajectory so far.

    ``simulate`` drives it as ``control(); world.step(); after_step()`` per step;
    the benchmark drives the same object to time DART's step on its own.
    """

    def __init__(
        self,
        morphology: Morphology,
        environment: Environment,
        *,
        dt: float,
        sample_every: int,
        record: bool = True,
        physics: dict[str, str] | None = None,
    ) -> None:
        self.morphology = morphology
        self.environment = environment
        self.dt = dt
        self.sample_every = sample_every
        self.robot = build_robot(morphology)
        self.world = build_world(self.robot, build_terrain(environment), dt=dt, **(physics or {}))
        self.start = np.array([*environment.start_xy_m, start_height(morphology, environment)])
        positions = self.robot.getPositions()
        positions[3:6] = self.start
        self.robot.setPositions(positions)
        self.controller = GaitController(morphology)
        self.bodies = [self.robot.getBodyNode(i) for i in range(self.robot.getNumBodyNodes())]
        self.fall_height = environment.lowest_surface_m - FALL_DEPTH_M
        self.commands = np.zeros(self.robot.getNumDofs())
        self.steps_done = 0
        self.record = record
        # Generalised positions at each sample; part poses are worked out once, at the end.
        self.sample_steps: list[int] = []
        self.samples: list[np.ndarray] = []
        self._sample(self.robot.getPositions())

    def _sample(self, state: np.ndarray) -> None:
        self.sample_steps.append(self.steps_done)
        self.samples.append(state)

    def control(self) -> None:
        joint_angles = self.robot.getPositions()[6:].tolist()
        self.commands[6:] = self.controller.command(self.steps_done * self.dt, joint_angles)
        self.robot.setCommands(self.commands)

    def after_step(self, *, last: bool) -> EndReason | None:
        """Count the step; every ``sample_every`` steps (and at the end) check and record. Returns why it ended."""
        self.steps_done += 1
        if self.steps_done % self.sample_every and not last:
            return None
        state = self.robot.getPositions()
        speed = float(np.abs(self.robot.getVelocities()).max())
        if not (np.all(np.isfinite(state)) and speed < EXPLODED_SPEED_M_S):
            return EndReason.UNSTABLE
        fell_off = state[5] < self.fall_height
        if self.record or last or fell_off:
            self._sample(state)
        if fell_off:
            return EndReason.FELL_OFF
        return EndReason.COMPLETED if last else None

    def result(self, reason: EndReason, wall_seconds: float) -> Result:
        end = self.robot.getPositions()[3:6]
        failed = reason is EndReason.UNSTABLE
        dx, dy = (math.nan, math.nan) if failed else (float(end[0] - self.start[0]), float(end[1] - self.start[1]))
        return Result(
            env=self.environment.name,
            fitness=math.nan if failed else fitness_of(dx, dy),
            dx=dx,
            dy=dy,
            reason=reason,
            sim_seconds=self.steps_done * self.dt,
            wall_seconds=wall_seconds,
            trajectory=self._trajectory(),
        )

    def _trajectory(self) -> Trajectory:
        """Part poses at every sample, by forward kinematics of the sampled generalised positions."""
        final_state = self.robot.getPositions()
        positions = np.empty((len(self.samples), len(self.bodies), 3))
        rotations = np.empty((len(self.samples), len(self.bodies), 3, 3))
        for index, state in enumerate(self.samples):
            self.robot.setPositions(state)
            for part, body in enumerate(self.bodies):
                frame = body.getWorldTransform()
                positions[index, part] = frame.translation()
                rotations[index, part] = frame.rotation()
        self.robot.setPositions(final_state)
        return Trajectory(
            times=np.asarray(self.sample_steps, dtype=float) * self.dt,
            positions=positions,
            quaternions=_quaternions_from_matrices(rotations),
            part_names=tuple(part.name for part in self.morphology.parts),
        )


def simulate(
    design: Design | Morphology,
    env: Environment | str,
    *,
    duration_s: float = DURATION_S,
    dt: float = TIME_STEP_S,
    sample_every: int = SAMPLE_EVERY_STEPS,
    record_trajectory: bool = True,
) -> Result:
    """Walk ``design`` on ``env`` for ``duration_s`` of simulated time.

    With ``record_trajectory=False`` (batch evolution) the trajectory holds only
    the first and last poses.
    """
    wall_start = time.perf_counter()
    morphology = design if isinstance(design, Morphology) else build_morphology(design)
    environment = load_environment(env) if isinstance(env, str) else env
    walk = Walk(morphology, environment, dt=dt, sample_every=sample_every, record=record_trajectory)
    total_steps = max(1, round(duration_s / dt))
    reason = None
    for step in range(total_steps):
        walk.control()
        walk.world.step()
        reason = walk.after_step(last=step == total_steps - 1)
        if reason is not None:
            break
    return walk.result(reason or EndReason.COMPLETED, time.perf_counter() - wall_start)
