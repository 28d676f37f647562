"""What the PointEncoder reads and the PointHead regresses, as a function of the metric waypoints."""

from __future__ import annotations

import torch
from torch import Tensor, nn

POINT_COORDINATES = ("metres", "normalized", "increments", "velocity_residual")


def waypoint_scale(state_stats: dict[str, Tensor] | None, history_length: int) -> Tensor:
    """Per-axis RMS of the past waypoints in `observation.state` (dataset statistics), in metres.

    The origin stays the robot at t, so only the spread is divided out; the history is the part of the
    state whose distribution mirrors the future's.
    """
    if not state_stats or "mean" not in state_stats or "std" not in state_stats:
        return torch.ones(2)
    mean = torch.as_tensor(state_stats["mean"], dtype=torch.float32).flatten()[: 2 * history_length]
    std = torch.as_tensor(state_stats["std"], dtype=torch.float32).flatten()[: 2 * history_length]
    rms = (mean.reshape(-1, 2) ** 2 + std.reshape(-1, 2) ** 2).mean(0).sqrt()
    return torch.where(torch.isfinite(rms) & (rms > 1e-3), rms, torch.ones(2))


def _first_in_row(rows: Tensor) -> Tensor:
    first = torch.ones_like(rows, dtype=torch.bool)
    first[1:] = rows[1:] != rows[:-1]
    return first


def previous_in_row(points: Tensor, rows: Tensor) -> Tensor:
    """For points listed row by row in order, the point before each in its row (the origin for the first)."""
    previous = torch.roll(points, 1, dims=0)
    return torch.where(_first_in_row(rows)[:, None], torch.zeros_like(previous), previous)


def before_previous_in_row(points: Tensor, rows: Tensor, before_first: Tensor) -> Tensor:
    """The point two before each in its row: `before_first[row]` (the robot's waypoint at t-1) for the
    first, the origin (the robot at t) for the second."""
    before = previous_in_row(previous_in_row(points, rows), rows)
    return torch.where(_first_in_row(rows)[:, None], before_first[rows].to(before), before)


class PointCoordinates(nn.Module):
    """`metres`: both sides in metres. `normalized`: divided by the dataset's waypoint scale, which is
    saved with the checkpoint. `increments`: the head regresses each waypoint's step from the previous
    one (the first from the robot at t). `velocity_residual`: the head regresses each waypoint's offset
    from constant velocity, the step before it repeated (the first repeats the step from t-1 to t), so an
    untrained head already extrapolates the history. The encoder always reads positions.
    """

    def __init__(self, mode: str, scale: Tensor | None = None):
        super().__init__()
        if mode not in POINT_COORDINATES:
            raise ValueError(f"point_coordinates must be one of {POINT_COORDINATES}, got {mode!r}.")
        self.mode = mode
        self.register_buffer("scale", torch.ones(2) if scale is None else scale.float().clone())

    def encoder_input(self, points: Tensor) -> Tensor:
        """Metric waypoints -> what the PointEncoder reads."""
        return points / self.scale.to(points) if self.mode == "normalized" else points

    def to_metres(self, head_output: Tensor, previous: Tensor, before_previous: Tensor) -> Tensor:
        """PointHead output -> the waypoint in metres, from the two waypoints before it (metres)."""
        if self.mode == "normalized":
            return head_output * self.scale.to(head_output)
        if self.mode == "increments":
            return previous + head_output
        if self.mode == "velocity_residual":
            return 2 * previous - before_previous + head_output
        return head_output

    def cumulative_to_metres(self, head_outputs: Tensor, previous_waypoint: Tensor) -> Tensor:
        """(B, T, 2) outputs of one pass (`fixed` mode) -> (B, T, 2) waypoints in metres;
        `previous_waypoint` (B, 2) is the robot's at t-1."""
        previous = torch.zeros_like(head_outputs[:, 0])
        before = previous_waypoint.to(previous)
        points = []
        for output in head_outputs.unbind(dim=1):
            point = self.to_metres(output, previous, before)
            points.append(point)
            previous, before = point, previous
        return torch.stack(points, dim=1)
