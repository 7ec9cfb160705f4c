"""The paper's gait: two leg groups cycling through three target poses.

Group 0 (the front-left leg's group) runs M1 M2 M3 while group 1 runs M2 M3 M1,
repeating. A group moves on to its next target when all its joints are within
0.01 rad of target, or 3 s after the other group last finished a motion,
whichever comes first. The timer runs once per finish of the other group, and
both groups count as having finished at t = 0, so two blocked groups take turns
every 3 s instead of waiting on each other for ever.

Poses (rad, hip to foot) are the reference implementation's; with DART's
joint axis +y a negative hip angle swings the foot forward (+x). The order
M1 = forward, M2 = backward, M3 = still was chosen by measurement: of the six
orders of the three poses it is the one that walks the neutral robot furthest
towards +x (8.6 cm in 30 s on Ground; two orders walk backwards).

Position loop: commanded joint velocity = kp (target - q), kp = 2, clipped to
2 rad/s. The paper's velocity PI loop (kp = 10, ki = 0.3) is replaced by DART's
servo actuator, which reaches the commanded velocity implicitly within the
joint torque limit (sim.world.JOINT_TORQUE_LIMIT_NM).
"""

from __future__ import annotations

import numpy as np

from sim.morphology import Morphology

STILL = {2: (-0.4, 0.8), 3: (-0.4, 0.5, 0.4)}
FORWARD = {2: (-0.9, 1.3), 3: (-1.2, 0.8, 0.4)}
BACKWARD = {2: (0.4, 0.4), 3: (0.3, 0.2, -0.2)}
MOTIONS = (FORWARD, BACKWARD, STILL)  # M1, M2, M3

POSITION_GAIN = 2.0
MAX_JOINT_SPEED = 2.0  # rad/s
ARRIVAL_TOLERANCE = 0.01  # rad
SWITCH_TIMEOUT = 3.0  # s after the other group finished its motion


class GaitController:
    """Steps with the world: ``command(t, q)`` gives joint velocity commands."""

    def __init__(self, morphology: Morphology) -> None:
        joints = morphology.parts[1:]
        link_counts = [morphology.design.legs[part.leg].num_links for part in joints]
        # targets[m, j]: target angle of joint j in motion m.
        self.targets = np.array(
            [[motion[count][part.link] for part, count in zip(joints, link_counts, strict=True)] for motion in MOTIONS]
        )
        group_of_joint = np.array([morphology.gait_groups[part.leg] for part in joints])
        self.group_masks = [group_of_joint == 0, group_of_joint == 1]
        self.phase = [0, 1]  # index into MOTIONS of each group's current target
        self.last_finish = [0.0, 0.0]
        self.current = self._current_targets()

    def _current_targets(self) -> np.ndarray:
        return np.where(self.group_masks[0], self.targets[self.phase[0] % 3], self.targets[self.phase[1] % 3])

    def _should_switch(self, group: int, t: float, error: np.ndarray) -> bool:
        if np.all(np.abs(error[self.group_masks[group]]) < ARRIVAL_TOLERANCE):
            return True
        other_finished = self.last_finish[1 - group]
        # The timer runs from the other group's last finish, once per finish.
        return self.last_finish[group] <= other_finished and t - other_finished >= SWITCH_TIMEOUT

    def command(self, t: float, q: np.ndarray) -> np.ndarray:
        error = self.current - q
        switching = [self._should_switch(group, t, error) for group in (0, 1)]
        for group in (0, 1):
            if switching[group]:
                self.phase[group] += 1
                self.last_finish[group] = t
        if switching[0] or switching[1]:
            self.current = self._current_targets()
            error = self.current - q
        return np.clip(POSITION_GAIN * error, -MAX_JOINT_SPEED, MAX_JOINT_SPEED)
