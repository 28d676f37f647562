"""Classical references that need no training: they read only the history and the goal."""

from collections.abc import Callable

import numpy as np

from ..geometry import split_state


def constant_velocity(history: np.ndarray, goal: np.ndarray, horizon: int) -> np.ndarray:
    """Keep the last step's displacement (the robot is at the origin now): (B, T, 2)."""
    velocity = -history[:, -1]  # from the last past waypoint to the origin, in one step
    steps = np.arange(1, horizon + 1)[None, :, None]
    return velocity[:, None, :] * steps


def goal_line(history: np.ndarray, goal: np.ndarray, horizon: int) -> np.ndarray:
    """Head straight for the goal at the recent speed, stopping there: (B, T, 2)."""
    speed = np.linalg.norm(history[:, -1], axis=-1, keepdims=True)
    distance = np.linalg.norm(goal, axis=-1, keepdims=True)
    direction = goal / np.maximum(distance, 1e-9)
    travelled = np.minimum(speed * np.arange(1, horizon + 1)[None, :], distance)
    return direction[:, None, :] * travelled[..., None]


BASELINES: dict[str, Callable[[np.ndarray, np.ndarray, int], np.ndarray]] = {
    "constant_velocity": constant_velocity,
    "goal_line": goal_line,
}


def baseline_prediction(name: str, state: np.ndarray, history_length: int, horizon: int) -> np.ndarray:
    """Waypoints of baseline `name` from `observation.state` (B, 2L+2)."""
    if name not in BASELINES:
        raise ValueError(f"Unknown baseline {name!r}; choose one of {sorted(BASELINES)}.")
    history, goal = split_state(state, history_length)
    return BASELINES[name](np.asarray(history), np.asarray(goal), horizon)
