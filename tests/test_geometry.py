import math

import torch

from lerobot_autotraces.geometry import compose_actions, split_state, waypoints_to_actions


def test_compose_actions_follows_a_circle():
    # Unit-speed arc of radius 2: each 1 s step turns 0.5 rad; the chord in the frame at the step start.
    radius, dtheta = 2.0, 0.5
    step = torch.tensor([radius * math.sin(dtheta), radius * (1 - math.cos(dtheta)), dtheta])
    poses = compose_actions(step.repeat(6, 1)[None])[0]
    for k, (x, y, yaw) in enumerate(poses.tolist(), start=1):
        assert abs(x - radius * math.sin(k * dtheta)) < 1e-5
        assert abs(y - radius * (1 - math.cos(k * dtheta))) < 1e-5
        assert abs(yaw - k * dtheta) < 1e-5


def test_waypoints_to_actions_round_trips():
    waypoints = torch.tensor([[[1.0, 0.0], [2.0, 0.5], [2.5, 1.5], [2.5, 1.5], [2.0, 3.0]]])
    actions = waypoints_to_actions(waypoints)
    assert torch.allclose(compose_actions(actions)[..., :2], waypoints, atol=1e-5)


def test_split_state():
    state = torch.arange(6.0)
    history, goal = split_state(state, 2)
    assert history.tolist() == [[0.0, 1.0], [2.0, 3.0]]
    assert goal.tolist() == [4.0, 5.0]
