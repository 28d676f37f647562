"""Recordings of what recovery looks like: starts off the route and pushes the planner then corrects.

A learned policy leaves the expert's states after its first mistake and has no label for them (covariate
shift). ChauffeurNet perturbs the start of logged drives and trains on the return; DART injects noise into
the expert's executed actions during collection. Here the start pose is displaced and turned, and during
the drive the executed turn rate is pushed aside for a moment now and then; the planner steers back from
wherever that left the robot. Every logged motion is still the one the robot executed, so the dataset
contract holds (no stored `action` is invented), and the frames after a push show the correction.
"""

import math
from dataclasses import dataclass

import numpy as np

from ..utils.setting_ranges import Range, check_fields
from .scenes import Scene

# Closest a perturbed start may come to an obstacle (m beyond the robot's radius).
START_MARGIN_M = 0.15


# The range of each recovery setting (a push every 0.001 s or a 1e9 m offset would stall the planner).
RECOVERY_RANGES: dict[str, Range] = {
    "start_offset_m": Range(0.0, 5.0),
    "start_yaw_deg": Range(0.0, 180.0),
    "push_interval_s": Range(0.0, 600.0),
    "push_duration_s": Range(0.05, 10.0),
    "push_turn_rate": Range(0.0, 5.0),
}


@dataclass(frozen=True)
class RecoverySettings:
    """How far from the expert's own states a recording is pushed (all zero: the plain expert)."""

    # Start displaced sideways from its pose by up to this much (m, uniform), kept clear of obstacles.
    start_offset_m: float = 0.0
    # Start heading turned by up to this much either way (degrees, uniform).
    start_yaw_deg: float = 0.0
    # Mean time between pushes on the executed turn rate (s; 0 = never).
    push_interval_s: float = 0.0
    # How long each push lasts (s).
    push_duration_s: float = 1.0
    # Turn rate added during a push (rad/s, random sign), within the robot's limit.
    push_turn_rate: float = 0.6

    def __post_init__(self) -> None:
        check_fields(self, RECOVERY_RANGES, prefix="recovery.")

    @property
    def active(self) -> bool:
        return bool(self.start_offset_m or self.start_yaw_deg or self.push_interval_s)


def perturbed_start(scene: Scene, settings: RecoverySettings, radius: float, rng: np.random.Generator):
    """The scene's start pose moved sideways and turned; the unmoved position if no try is clear."""
    x, y, yaw = scene.robot_start
    yaw += math.radians(rng.uniform(-settings.start_yaw_deg, settings.start_yaw_deg))
    field = scene.obstacle_field
    for _ in range(20):
        side = rng.uniform(-settings.start_offset_m, settings.start_offset_m)
        candidate = np.array([x - side * math.sin(yaw), y + side * math.cos(yaw)])
        if field.clearance(candidate[None])[0] > radius + START_MARGIN_M:
            return np.array([*candidate, yaw])
    return np.array([x, y, yaw])


class TurnPushes:
    """Random pushes on the executed turn rate, drawn step by step (a Poisson process of pushes)."""

    def __init__(self, settings: RecoverySettings, dt_s: float, rng: np.random.Generator):
        self.settings = settings
        self.dt_s = dt_s
        self.rng = rng
        self.left_s = 0.0
        self.turn = 0.0

    def __call__(self, turn: float, max_turn_rate: float) -> float:
        """The turn rate the robot executes this step, given the planner's."""
        s = self.settings
        if self.left_s <= 0 and s.push_interval_s > 0 and self.rng.uniform() < self.dt_s / s.push_interval_s:
            self.left_s = s.push_duration_s
            self.turn = s.push_turn_rate * self.rng.choice([-1.0, 1.0])
        if self.left_s <= 0:
            return turn
        self.left_s -= self.dt_s
        return float(np.clip(turn + self.turn, -max_turn_rate, max_turn_rate))
