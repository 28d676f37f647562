"""What the ground-truth motion of a sample says, in numbers: meta-actions and trajectory statistics.

The instruction quotes these facts to the VLM, and the geometric backend writes its rationale from
them alone.
"""

import math
from dataclasses import dataclass

import numpy as np

from .meta_actions import MetaActionConfig, dominant_motion, meta_actions, run_length
from .samples import NavigationSample


@dataclass(frozen=True)
class TrajectoryFacts:
    # Meta-action per stretch of the future path (S straight, L left, R right).
    labels: tuple[str, ...]
    # Seconds the future covers.
    horizon_s: float
    # Length of the future path, metres.
    path_length_m: float
    # Mean speed over the future, m/s.
    speed_mps: float
    # Goal distance and bearing (degrees, positive = left of straight ahead).
    goal_distance_m: float
    goal_bearing_deg: float
    # Largest sideways distance of the future path from the straight line to the goal, signed
    # (positive = left of that line); 0 when the goal is too close for a line to mean anything.
    deviation_m: float
    # Heading change from t to the end of the future, degrees (positive = left).
    heading_change_deg: float

    @property
    def run_length(self) -> str:
        return run_length(list(self.labels))

    @property
    def motion(self) -> str:
        return dominant_motion(list(self.labels))

    @property
    def meta_actions_text(self) -> str:
        return " ".join(self.labels)


def _signed_deviation(future: np.ndarray, goal: np.ndarray, min_goal_m: float = 0.5) -> float:
    distance = float(np.linalg.norm(goal))
    if distance < min_goal_m or len(future) == 0:
        return 0.0
    direction = goal / distance
    lateral = direction[0] * future[:, 1] - direction[1] * future[:, 0]
    return float(lateral[np.argmax(np.abs(lateral))])


def trajectory_facts(sample: NavigationSample, config: MetaActionConfig) -> TrajectoryFacts:
    future = sample.future
    points = np.concatenate([np.zeros((1, 2)), future])
    length = float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())
    horizon = len(future) * sample.spacing_s
    if len(future) >= 2:
        last = future[-1] - future[-2]
        heading = math.degrees(math.atan2(last[1], last[0]))
    else:
        heading = 0.0
    return TrajectoryFacts(
        labels=tuple(meta_actions(future, config)),
        horizon_s=horizon,
        path_length_m=length,
        speed_mps=length / horizon if horizon > 0 else 0.0,
        goal_distance_m=float(np.linalg.norm(sample.goal)),
        goal_bearing_deg=math.degrees(math.atan2(sample.goal[1], sample.goal[0])),
        deviation_m=_signed_deviation(future, sample.goal),
        heading_change_deg=heading,
    )
