import numpy as np
import pytest

from lerobot_autotraces.cot.meta_actions import dominant_motion, meta_actions, run_length
from lerobot_autotraces.eval.plots import choose_cases


def _to_robot_frame(world: np.ndarray, x0: float, y0: float, yaw0: float) -> np.ndarray:
    """Express a world path in the frame of a robot at (x0, y0, yaw0), dropping the start point."""
    c, s = np.cos(yaw0), np.sin(yaw0)
    d = world - [x0, y0]
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1)[1:]


def _arc(radius: float, length: float, rate: float, sign: float) -> np.ndarray:
    s = np.linspace(0, length, int(length * rate) + 1)
    return np.stack([radius * np.sin(s / radius), sign * radius * (1 - np.cos(s / radius))], axis=1)


def _s_curve(rate: float) -> np.ndarray:
    left = _arc(3.0, 4.0, rate, 1.0)
    theta = 4.0 / 3.0
    end, c, s = left[-1], np.cos(theta), np.sin(theta)
    right = _arc(3.0, 4.0, rate, -1.0)[1:]
    right = end + np.stack([c * right[:, 0] - s * right[:, 1], s * right[:, 0] + c * right[:, 1]], axis=1)
    return np.concatenate([left, right])


STARTS = [(0.0, 0.0, 0.0), (5.0, -3.0, 1.2), (-2.0, 7.0, -2.5)]
RATES = [2.0, 5.0, 13.0]


@pytest.mark.parametrize("rate", RATES)
@pytest.mark.parametrize("start", STARTS)
def test_shapes_give_their_labels_for_any_rate_and_start(rate, start):
    x0, y0, yaw0 = start
    c, s = np.cos(yaw0), np.sin(yaw0)

    def placed(path):  # put a robot-frame path into the world at `start`, then read it back
        world = np.stack([x0 + c * path[:, 0] - s * path[:, 1], y0 + s * path[:, 0] + c * path[:, 1]], axis=1)
        return _to_robot_frame(np.concatenate([[[x0, y0]], world]), x0, y0, yaw0)

    line = np.stack([np.linspace(0, 8, int(8 * rate) + 1), np.zeros(int(8 * rate) + 1)], axis=1)[1:]
    assert set(meta_actions(placed(line))) == {"S"}
    assert set(meta_actions(placed(_arc(3.0, 8.0, rate, 1.0)[1:]))) == {"L"}
    assert set(meta_actions(placed(_arc(3.0, 8.0, rate, -1.0)[1:]))) == {"R"}
    labels = meta_actions(placed(_s_curve(rate)[1:]))
    assert run_length(labels).split()[0].startswith("L") and run_length(labels).split()[-1].startswith("R")
    assert dominant_motion(labels) == "zigzag"


def test_same_sequence_across_rates():
    sequences = {tuple(meta_actions(_s_curve(rate)[1:])) for rate in RATES}
    assert len(sequences) == 1


def test_run_length_and_stationary_path():
    assert run_length(["S", "S", "L", "L", "S"]) == "S2 L2 S1"
    assert meta_actions(np.zeros((5, 2))) == ["S"]


def _heading_path(first_heading: float, steps: int = 12, turn_after: int = 3) -> np.ndarray:
    """0.7 m steps: straight at `first_heading` (rad, left positive), then a right turn of 0.3 rad a step."""
    heading, point, points = first_heading, np.zeros(2), []
    for k in range(steps):
        heading -= 0.0 if k < turn_after else 0.3
        point = point + 0.7 * np.array([np.cos(heading), np.sin(heading)])
        points.append(point)
    return np.array(points)


def test_the_right_case_never_first_heads_left():
    misleading = _heading_path(0.2)  # heads left, then turns right: labelled "right", and the longest
    clean = _heading_path(0.0, steps=10)
    assert dominant_motion(meta_actions(misleading)) == dominant_motion(meta_actions(clean)) == "right"
    truth = np.stack([misleading[:10], clean])
    assert choose_cases(truth, np.array([10, 10]), horizon=10) == {"right": 1}
    # With no one-way turn of its class, the longest still stands in for it.
    assert choose_cases(truth[:1], np.array([10]), horizon=10) == {"right": 0}
