"""Steering towards a later predicted waypoint (pure pursuit): one step along the arc through it."""

import numpy as np
import pytest

from lerobot_autotraces.envs import AutoTracesSocialNavEnv
from lerobot_autotraces.eval.closed_loop_drivers import make_driver, steer_towards
from lerobot_autotraces.eval.metrics import EvalError


def _arc(radius: float, step: float, count: int) -> np.ndarray:
    """Points every `step` m of arc along a circle of `radius` leaving the origin along +x (left turn)."""
    angles = step * np.arange(1, count + 1) / radius
    return np.stack([radius * np.sin(angles), radius * (1 - np.cos(angles))], axis=1)


def test_the_first_waypoint_is_driven_to_unchanged():
    waypoints = np.random.default_rng(0).normal(size=(4, 10, 2))
    np.testing.assert_array_equal(steer_towards(waypoints, 1), waypoints[:, 0])


def test_on_a_circle_every_look_ahead_point_keeps_the_robot_on_that_circle():
    path = _arc(radius=5.0, step=1.0, count=10)[None]
    for waypoint in (2, 5, 10):
        point = steer_towards(path, waypoint)[0]
        assert np.hypot(point[0], point[1] - 5.0) == pytest.approx(5.0)
        assert np.hypot(*point) == pytest.approx(np.hypot(*path[0, 0]), rel=1e-2)  # one step as long


def test_a_later_look_ahead_point_turns_less_towards_a_parallel_path():
    # A straight path 0.5 m to the left: steering at the first point turns hardest.
    path = np.stack([np.arange(1.0, 11.0), np.full(10, 0.5)], axis=1)[None]
    sideways = [steer_towards(path, waypoint)[0, 1] for waypoint in (1, 2, 5, 10)]
    assert sideways[0] == 0.5 and np.all(np.diff(sideways) < 0) and sideways[-1] > 0
    straight = np.stack([np.arange(1.0, 11.0), np.zeros(10)], axis=1)[None]
    np.testing.assert_allclose(steer_towards(straight, 5)[0], [1.0, 0.0])


def test_a_look_ahead_point_behind_the_robot_falls_back_to_the_first_waypoint():
    path = np.array([[[0.8, 0.1], [0.2, 0.9], [-0.5, 1.2]]])
    np.testing.assert_array_equal(steer_towards(path, 3), path[:, 0])


def test_steering_is_refused_for_a_reference():
    with pytest.raises(EvalError, match="steer_waypoint=3: straight_to_goal predicts no waypoints"):
        make_driver("straight_to_goal", AutoTracesSocialNavEnv(task="corridor"), steer_waypoint=3)
