"""SE(2) helpers: the dataset's per-step motions (dx, dy, dyaw) <-> waypoints in the robot frame at t."""

import torch
from torch import Tensor


def compose_actions(actions: Tensor) -> Tensor:
    """Chain per-step motions into future poses in the frame at t.

    Each action k is the motion from step k to k+1 expressed in the frame of step k, so pose k+1 is
    pose k composed with action k. Returns (..., T, 3) poses (x, y, yaw); waypoints are [..., :2].
    """
    x = torch.zeros_like(actions[..., 0, 0])
    y = torch.zeros_like(x)
    yaw = torch.zeros_like(x)
    poses = []
    for k in range(actions.shape[-2]):
        dx, dy, dyaw = actions[..., k, 0], actions[..., k, 1], actions[..., k, 2]
        cos, sin = torch.cos(yaw), torch.sin(yaw)
        x = x + cos * dx - sin * dy
        y = y + sin * dx + cos * dy
        yaw = yaw + dyaw
        poses.append(torch.stack([x, y, yaw], dim=-1))
    return torch.stack(poses, dim=-2)


def waypoints_to_actions(waypoints: Tensor) -> Tensor:
    """Per-step motions whose composition visits `waypoints` (..., T, 2) exactly.

    Headings are not predicted, so the robot is taken to face along each segment it drives; a
    zero-length segment keeps the previous heading.
    """
    origin = torch.zeros_like(waypoints[..., :1, :])
    points = torch.cat([origin, waypoints], dim=-2)
    deltas = points[..., 1:, :] - points[..., :-1, :]
    headings = []
    heading = torch.zeros_like(deltas[..., 0, 0])
    for k in range(deltas.shape[-2]):
        length = deltas[..., k, :].norm(dim=-1)
        direction = torch.atan2(deltas[..., k, 1], deltas[..., k, 0])
        heading = torch.where(length > 1e-6, direction, heading)
        headings.append(heading)
    end_yaw = torch.stack(headings, dim=-1)
    start_yaw = torch.cat([torch.zeros_like(end_yaw[..., :1]), end_yaw[..., :-1]], dim=-1)
    cos, sin = torch.cos(start_yaw), torch.sin(start_yaw)
    dx = cos * deltas[..., 0] + sin * deltas[..., 1]
    dy = -sin * deltas[..., 0] + cos * deltas[..., 1]
    dyaw = torch.atan2(torch.sin(end_yaw - start_yaw), torch.cos(end_yaw - start_yaw))
    return torch.stack([dx, dy, dyaw], dim=-1)


def split_state(state: Tensor, history_length: int) -> tuple[Tensor, Tensor]:
    """`observation.state` (..., 2L+2) -> past waypoints (..., L, 2) and goal (..., 2)."""
    history = state[..., : 2 * history_length].reshape(*state.shape[:-1], history_length, 2)
    goal = state[..., 2 * history_length : 2 * history_length + 2]
    return history, goal
