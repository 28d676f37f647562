"""Per-episode social-navigation metrics on hand-made trajectories whose values are known."""

import math

import numpy as np
import pytest

from lerobot_autotraces.envs.social_metrics import EpisodeLog, episode_metrics
from lerobot_autotraces.world.scenes import Scene

DT = 0.1


def _log(robot, goals, people=None, radii=(), clearance=None, reached=None, timed_out=False) -> EpisodeLog:
    robot = np.asarray(robot, dtype=np.float64)
    scene = Scene(
        family="corridor",
        seed=0,
        bounds=(-50.0, -50.0, 50.0, 50.0),
        obstacles=(),
        pedestrians=(),
        robot_start=tuple(robot[0]),
        robot_goals=tuple(goals),
        floor_colours=((0, 0, 0), (0, 0, 0)),
        tile_m=1.0,
        sky=(0, 0, 0),
    )
    return EpisodeLog(
        scene=scene,
        dt_s=DT,
        robot=robot,
        people=np.zeros((len(robot), 0, 2)) if people is None else np.asarray(people, np.float64),
        people_radii=np.asarray(radii, np.float64),
        robot_radius=0.4,
        obstacle_clearance=np.ones(len(robot)) if clearance is None else np.asarray(clearance, np.float64),
        subgoals=np.zeros((0, 2)),
        goals_reached=len(goals) if reached is None else reached,
        timed_out=timed_out,
    )


def _straight(length: float = 10.0, speed: float = 1.0) -> np.ndarray:
    """x from 0 to `length` at `speed`, facing +x, one row every DT."""
    x = np.arange(round(length / (speed * DT)) + 1) * speed * DT
    return np.stack([x, np.zeros_like(x), np.zeros_like(x)], 1)


def test_straight_run_past_a_person():
    robot = _straight()
    person = np.broadcast_to([5.0, 1.0], (len(robot), 1, 2))  # 1 m beside the line: gap 1 - 0.4 - 0.25
    m = episode_metrics(_log(robot, [(10.0, 0.0)], person, [0.25]))
    assert m["success"] and not m["collision"] and not m["timeout"]
    assert m["time_s"] == pytest.approx(10.0) and m["time_to_goal_s"] == pytest.approx(10.0)
    assert m["path_length_m"] == pytest.approx(10.0) and m["straight_line_m"] == pytest.approx(10.0)
    assert m["path_length_ratio"] == pytest.approx(1.0) and m["spl"] == pytest.approx(1.0)
    assert m["min_person_distance_m"] == pytest.approx(0.35)
    # Gap below 0.45 m for |x - 5| < sqrt(1.1^2 - 1) = 0.458: x = 4.6 .. 5.4, 9 of 101 rows; below 1.2 m
    # for |x - 5| < sqrt(1.85^2 - 1) = 1.556: x = 3.5 .. 6.5, 31 rows.
    assert m["intimate_space_share"] == pytest.approx(9 / 101)
    assert m["personal_space_share"] == pytest.approx(31 / 101)
    assert m["path_irregularity_rad_per_m"] == pytest.approx(0.0, abs=1e-9)
    assert m["mean_jerk_mps3"] == pytest.approx(0.0, abs=1e-6)
    assert m["mean_speed_mps"] == pytest.approx(1.0)


def test_turning_on_the_spot_is_irregular_and_a_cubic_has_constant_jerk():
    half = _straight(5.0)
    spin = np.concatenate([np.linspace(0, math.pi / 2, 6), np.linspace(math.pi / 2, 0, 6)[1:]] * 2)
    turns = np.column_stack([np.full(len(spin), 5.0), np.zeros(len(spin)), spin])
    robot = np.concatenate([half, turns[1:], half[1:] + [5.0, 0.0, 0.0]])
    m = episode_metrics(_log(robot, [(10.0, 0.0)]))
    assert m["path_length_m"] == pytest.approx(10.0)
    assert m["path_irregularity_rad_per_m"] == pytest.approx(2 * math.pi / 10)  # 4 quarter turns, none needed

    t = np.arange(30) * DT
    cubic = np.stack([t**3, np.zeros_like(t), np.zeros_like(t)], 1)
    assert episode_metrics(_log(cubic, [(cubic[-1, 0], 0.0)]))["mean_jerk_mps3"] == pytest.approx(6.0)


def test_turns_the_course_needs_are_not_irregular():
    corner = np.concatenate(
        [
            _straight(3.0),
            [[3.0, 0.0, a] for a in np.linspace(0, math.pi / 2, 5)[1:]],
            [[3.0, y, math.pi / 2] for y in np.arange(1, 31) * 0.1],
        ]
    )
    m = episode_metrics(_log(corner, [(3.0, 0.0), (3.0, 3.0)]))
    assert m["path_irregularity_rad_per_m"] == pytest.approx(0.0, abs=1e-9)
    assert m["straight_line_m"] == pytest.approx(6.0) and m["success"]


def test_collisions_and_timeouts_are_no_success():
    robot = _straight(2.0)
    clearance = np.ones(len(robot))
    clearance[10] = -0.01
    m = episode_metrics(_log(robot, [(2.0, 0.0)], clearance=clearance))
    assert m["collision"] and m["collision_obstacle"] and not m["collision_person"]
    assert not m["success"] and math.isnan(m["time_to_goal_s"]) and m["spl"] == 0.0

    person = np.broadcast_to([1.0, 0.5], (len(robot), 1, 2))  # centre 0.5 m off: bodies overlap at x = 1
    m = episode_metrics(_log(robot, [(2.0, 0.0)], person, [0.25]))
    assert m["collision_person"] and not m["collision_obstacle"] and not m["success"]
    assert m["min_person_distance_m"] == pytest.approx(-0.15)

    m = episode_metrics(_log(robot, [(5.0, 0.0)], reached=0, timed_out=True))
    assert m["timeout"] and not m["success"] and m["goals_reached"] == 0
    assert m["path_length_ratio"] == pytest.approx(2.0 / 5.0)
    assert math.isnan(m["min_person_distance_m"])  # nobody there
