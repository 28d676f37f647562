"""Per-episode social-navigation metrics, named and defined as SocNavBench, HuNavSim and Francis et al.
2023 ("Principles and guidelines for evaluating social robot navigation algorithms") do, so closed-loop
results compare with that literature.

They are computed from the trajectory at the simulation's resolution (every 0.05 s world step), not at the
policy's 1 Hz: a brush with a person between two frames still counts. Distances to people are between the
bodies (centre distance less both radii, 0 = contact), since the robot's 0.4 m radius alone exceeds the
0.45 m intimate zone measured between centres.
"""

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from lerobot_autotraces.world.scenes import Scene

# Hall's proxemic zones (m), between bodies: intimate, personal.
INTIMATE_M = 0.45
PERSONAL_M = 1.2


@dataclass
class EpisodeLog:
    """One episode's trajectory at world-step resolution, with what a top-down plot of it needs."""

    # The scene (obstacles, bounds, the goals in order).
    scene: Scene
    # Time between rows (s).
    dt_s: float
    # Robot pose (x, y, yaw) per world step (n, 3); row 0 is the start.
    robot: np.ndarray
    # Pedestrian positions per world step (n, P, 2).
    people: np.ndarray
    # Pedestrian body radii (P,).
    people_radii: np.ndarray
    # Robot body radius (m).
    robot_radius: float
    # Robot clearance from obstacles and the walkable bounds per world step (n,); negative = contact.
    obstacle_clearance: np.ndarray
    # The goal the state carried at each policy step (K, 2), world frame.
    subgoals: np.ndarray
    # How many of the scene's goals were reached, in order.
    goals_reached: int
    # The episode hit its time limit.
    timed_out: bool

    @property
    def goals(self) -> np.ndarray:
        return np.asarray(self.scene.robot_goals, dtype=np.float64).reshape(-1, 2)

    @property
    def reached_goal(self) -> bool:
        return self.goals_reached == len(self.goals)


def person_gaps(
    positions: np.ndarray, people: np.ndarray, people_radii: np.ndarray, robot_radius: float
) -> np.ndarray:
    """Gap (..., ) between the robot's body at `positions` (..., 2) and the nearest person's among `people`
    (..., P, 2); +inf without people."""
    if people.shape[-2] == 0:
        return np.full(positions.shape[:-1], np.inf)
    distance = np.linalg.norm(people - positions[..., None, :], axis=-1)
    return (distance - people_radii - robot_radius).min(axis=-1)


def _course(log: EpisodeLog) -> np.ndarray:
    """Start, then the scene's goals in order: the straight-line course the episode asks for."""
    return np.concatenate([log.robot[:1, :2], log.goals])


def _rotation_needed(yaw: float, points: np.ndarray) -> float:
    """Least turning (rad) to drive the polyline `points` straight, starting with heading `yaw`."""
    legs = np.diff(points, axis=0)
    legs = legs[np.linalg.norm(legs, axis=1) > 1e-9]
    if len(legs) == 0:
        return 0.0
    headings = np.concatenate([[yaw], np.arctan2(legs[:, 1], legs[:, 0])])
    return float(np.abs(np.angle(np.exp(1j * np.diff(headings)))).sum())


def episode_metrics(log: EpisodeLog) -> dict[str, Any]:
    """The metrics of the episode so far (all of them valid mid-episode, for running values).

    success: every goal reached, in order, with no collision before the time limit; collision_*: any
    contact with an obstacle (walls and the walkable bounds included) or a person; timeout: the time limit
    ended it. time_to_goal_s: NaN unless successful. straight_line_m: start through the goals, as the crow
    flies; path_length_ratio = path_length_m / straight_line_m (SocNavBench; below 1 while unfinished);
    spl = success x straight / max(path, straight). min_person_distance_m: the closest body gap;
    *_space_share: share of the time a person is within 0.45 m (intimate) or 1.2 m (personal, intimate
    included) (HuNavSim). path_irregularity_rad_per_m: turning beyond what driving straight through the
    goals reached (then to where the robot stands) needs, per metre (SocNavBench, after Guzzi et al. 2013).
    mean_jerk_mps3: mean magnitude of the third derivative of the position.
    """
    dt, xy, yaw = log.dt_s, log.robot[:, :2], log.robot[:, 2]
    steps = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    path = float(steps.sum())
    straight = float(np.linalg.norm(np.diff(_course(log), axis=0), axis=1).sum())
    collision_obstacle = bool((log.obstacle_clearance < 0).any())
    gaps = person_gaps(xy, log.people, log.people_radii, log.robot_radius)
    collision_person = bool((gaps < 0).any())
    collision = collision_obstacle or collision_person
    success = log.reached_goal and not collision
    duration = dt * (len(xy) - 1)

    turned = float(np.abs(np.angle(np.exp(1j * np.diff(yaw)))).sum())
    targets = np.concatenate([xy[:1], log.goals[: log.goals_reached], xy[-1:]])
    needed = _rotation_needed(float(yaw[0]), targets)
    jerk = np.linalg.norm(np.diff(xy, n=3, axis=0), axis=1) / dt**3 if len(xy) > 3 else np.zeros(0)
    return {
        "success": success,
        "collision": collision,
        "collision_obstacle": collision_obstacle,
        "collision_person": collision_person,
        "timeout": bool(log.timed_out),
        "goals_reached": int(log.goals_reached),
        "time_s": duration,
        "time_to_goal_s": duration if success else math.nan,
        "path_length_m": path,
        "straight_line_m": straight,
        "path_length_ratio": path / straight if straight > 0 else math.nan,
        "spl": straight / max(path, straight) if success and straight > 0 else 0.0,
        "min_person_distance_m": float(gaps.min()) if np.isfinite(gaps).any() else math.nan,
        "intimate_space_share": float((gaps < INTIMATE_M).mean()),
        "personal_space_share": float((gaps < PERSONAL_M).mean()),
        "path_irregularity_rad_per_m": max(turned - needed, 0.0) / path if path > 0 else math.nan,
        "mean_speed_mps": path / duration if duration > 0 else 0.0,
        "mean_jerk_mps3": float(jerk.mean()) if len(jerk) else math.nan,
    }
