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

from evorobogami.sim.morphology import Morphology

STILL = {2: (-0.4, 0.8), 3: (-0.4, 0.5, 0.4)}
FORWARD = {2: (-0.9, 1.3), 3: (-1.2, 0.8, 0.4)}
BACKWARD = {2: (0.4, 0.4), 3: (0.3, 0.2, -0.2)}
MOTIONS = (FORWARD, BACKWARD, STILL)  # M1, M2, M3

POSITION_GAIN = 2.0
MAX_JOINT_SPEED = 2.0  # rad/s
ARRIVAL_TOLERANCE = 0.01  # rad
SWITCH_TIMEOUT = 3.0  # s after the other group finished its motion


class GaitController:
    """Steps with the world: ``command(t, q, out)`` writes joint velocity commands.

    Works on plain Python floats: with a dozen joints that is about twice as
    fast as numpy, and this runs at every physics step.
    """

    def __init__(self, morphology: Morphology) -> None:
        joints = morphology.parts[1:]
        link_counts = [morphology.design.legs[part.leg].num_links for part in joints]
        # targets[m][j]: target angle of joint j in motion m.
        self.targets = [
            [motion[count][part.link] for part, count in zip(joints, link_counts, strict=True)] for motion in MOTIONS
        ]
        self.group_of_joint = [morphology.gait_groups[part.leg] for part in joints]
        self.group_joints = [
            [j for j, group in enumerate(self.group_of_joint) if group == wanted] for wanted in (0, 1)
        ]
        self.phase = [0, 1]  # index into MOTIONS of each group's current target
        self.last_finish = [0.0, 0.0]
        self.current = self._current_targets()

    def _current_targets(self) -> list[float]:
        by_group = [self.targets[self.phase[0] % 3], self.targets[self.phase[1] % 3]]
        return [by_group[group][j] for j, group in enumerate(self.group_of_joint)]

    def _should_switch(self, group: int, t: float, error: list[float]) -> bool:
        for j in self.group_joints[group]:  # a loop that stops at the first joint still moving
            if not -ARRIVAL_TOLERANCE < error[j] < ARRIVAL_TOLERANCE:
                break
        else:
            return True
        other_finished = self.last_finish[1 - group]
        # The timer runs from the other group's last finish, once per finish.
        return self.last_finish[group] <= other_finished and t - other_finished >= SWITCH_TIMEOUT

    def command(self, t: float, q: list[float]) -> list[float]:
        """Joint velocity commands (rad/s) for joint angles ``q`` at time ``t``."""
        error = [target - angle for target, angle in zip(self.current, q, strict=True)]
        switch_0, switch_1 = self._should_switch(0, t, error), self._should_switch(1, t, error)
        if switch_0 or switch_1:
            for group, switching in ((0, switch_0), (1, switch_1)):
                if switching:
                    self.phase[group] += 1
                    self.last_finish[group] = t
            self.current = self._current_targets()
            error = [target - angle for target, angle in zip(self.current, q, strict=True)]
        top, limit, gain = MAX_JOINT_SPEED, MAX_JOINT_SPEED / POSITION_GAIN, POSITION_GAIN
        return [top if e > limit else (-top if e < -limit else gain * e) for e in error]
