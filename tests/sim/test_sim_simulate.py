"""The simulation: fitness, determinism, walking, falling off, walls, failed runs, CLI."""

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from evorobogami.sim.design import neutral_design
from evorobogami.sim.environments import load_environment
from evorobogami.sim.morphology import build_morphology
from evorobogami.sim.simulation import (
    Trajectory,
    Walk,
    fitness_of,
    rest_pose_transforms,
    simulate,
)
from evorobogami.sim.summary import EndReason

# The neutral robot walks 8.6 cm forward on Ground in 30 s (docs/simulation.md, "Simulation");
# the test asks for more than half of that.
NEUTRAL_GROUND_MIN_DX_M = 0.05


def test_fitness_is_forward_distance_minus_half_the_sideways_drift():
    assert fitness_of(1.0, 0.4) == pytest.approx(0.8)
    assert fitness_of(1.0, -0.4) == pytest.approx(0.8)
    assert fitness_of(-0.2, 0.0) == pytest.approx(-0.2)
    result = simulate(neutral_design(), "sine", duration_s=2.0)
    assert result.fitness == result.dx - 0.5 * abs(result.dy)


def test_the_same_design_and_environment_give_bit_identical_results():
    first = simulate(neutral_design(), "practice", duration_s=3.0)
    second = simulate(neutral_design(), "practice", duration_s=3.0)
    assert first.fitness == second.fitness and first.dx == second.dx and first.dy == second.dy
    assert np.array_equal(first.trajectory.positions, second.trajectory.positions)
    assert np.array_equal(first.trajectory.quaternions, second.trajectory.quaternions)


@pytest.mark.slow
def test_the_neutral_robot_walks_forward_on_ground():
    result = simulate(neutral_design(), "ground")
    assert result.reason == EndReason.COMPLETED and not result.fell_off and not result.failed
    assert result.sim_seconds == 30.0
    assert result.dx > NEUTRAL_GROUND_MIN_DX_M
    assert abs(result.dy) < 0.1 * result.dx


def test_the_trajectory_starts_at_the_start_pose_and_samples_every_part():
    morphology = build_morphology(neutral_design())
    env = load_environment("sine")
    result = simulate(morphology, env, duration_s=2.0)
    trajectory = result.trajectory
    assert trajectory.positions.shape == (len(trajectory.times), len(morphology.parts), 3)
    assert trajectory.times[0] == 0.0 and trajectory.times[-1] == pytest.approx(2.0)
    assert np.allclose(trajectory.transforms(0), rest_pose_transforms(morphology, env), atol=1e-12)
    # The start pose is 2 cm above the terrain at the lowest point of the robot.
    feet = rest_pose_transforms(morphology, env)[[3, 6, 9, 12], :3, 3]
    clearance = feet[:, 2] - 0.01 - env.height_at(feet[:, 0], feet[:, 1])
    assert clearance.min() == pytest.approx(0.02, abs=2e-3)
    restored = Trajectory.from_npz_bytes(trajectory.to_npz_bytes())
    assert np.array_equal(restored.positions, trajectory.positions) and restored.part_names == trajectory.part_names


def test_a_robot_started_beyond_an_edge_falls_off_and_keeps_the_fitness_of_its_last_position():
    ground = load_environment("ground")
    beyond = dataclasses.replace(ground, start_xy_m=(ground.length_m / 2 + 0.3, 0.0))
    result = simulate(neutral_design(), beyond)
    assert result.fell_off and result.reason == EndReason.FELL_OFF and not result.failed
    assert result.sim_seconds < 1.0
    assert math.isfinite(result.fitness) and result.fitness == fitness_of(result.dx, result.dy)


def _push_sideways(env: str, force_n: float, seconds: float) -> float:
    """Body y after pushing the neutral robot towards -y for ``seconds``."""
    walk = Walk(build_morphology(neutral_design()), load_environment(env), dt=0.005, sample_every=20)
    body = walk.robot.getBodyNode(0)
    for _ in range(round(seconds / 0.005)):
        walk.control()
        body.setExtForce(np.array([0.0, -force_n, 0.0]))
        walk.world.step()
        walk.after_step(last=False)
    return float(walk.robot.getPositions()[4])


def test_the_valley_wall_stops_a_robot_pushed_sideways():
    # 10 N, more than the 0.74 kg robot's weight, rolls it over and over far past
    # y = -0.3 m on flat ground...
    assert _push_sideways("ground", force_n=10.0, seconds=2.0) < -0.3
    # ...but in the valley the vertical wall at y = -0.10 m holds the body (5 cm wide, legs outside it).
    assert _push_sideways("valley", force_n=10.0, seconds=2.0) > -0.10


def test_an_exploding_state_ends_the_run_as_a_failed_evaluation():
    walk = Walk(build_morphology(neutral_design()), load_environment("ground"), dt=0.005, sample_every=20)
    walk.robot.getBodyNode(0).addExtForce(np.array([0.0, 0.0, 1e7]))
    walk.world.step()
    reason = None
    for _ in range(40):
        reason = walk.after_step(last=False)
        if reason:
            break
    assert reason == EndReason.UNSTABLE
    result = walk.result(reason, wall_seconds=0.0)
    assert result.failed and math.isnan(result.fitness)
    summary = result.summary().to_json()
    assert summary["fitness"] is None and summary["reason"] == "unstable"
    json.dumps(summary, allow_nan=False)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "evorobogami.cli", *args], capture_output=True, text=True)


@pytest.mark.slow
def test_cli_prints_one_json_object_with_the_result():
    completed = _cli("simulate", "data/designs/neutral.json", "--env", "ground", "--duration", "1", "--json")
    assert completed.returncode == 0, completed.stderr
    result = json.loads(completed.stdout)
    for key in ("fitness", "dx", "dy", "fell_off", "reason", "sim_seconds", "wall_seconds"):
        assert key in result
    assert result["sim_seconds"] == 1.0


@pytest.mark.parametrize(
    ("content", "args", "expected"),
    [
        ('{"schema_version": 1}', [], "missing"),
        ("not json", [], "not valid JSON"),
        (None, [], "cannot read design file"),
        ("{}", ["--env", "moon"], "invalid choice: 'moon'"),
        ("neutral", ["--duration", "-1"], "--duration"),
    ],
)
def test_cli_bad_input_is_one_line_and_exit_2(tmp_path, content, args, expected):
    path = tmp_path / "design.json"
    if content == "neutral":
        content = Path("data/designs/neutral.json").read_text()
    if content is not None:
        path.write_text(content)
    completed = _cli("simulate", str(path), *args)
    assert completed.returncode == 2
    lines = completed.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0] and "Traceback" not in completed.stderr
