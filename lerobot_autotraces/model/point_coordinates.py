"""What the PointEncoder reads and the PointHead regresses, as a function of the metric waypoints."""

from __future__ import annotations

import torch
from torch import Tensor, nn

POINT_COORDINATES = ("metres", "normalized", "increments")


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


def previous_in_row(points: Tensor, rows: Tensor) -> Tensor:
    """For points listed row by row in order, the point before each in its row (the origin for the first)."""
    previous = torch.roll(points, 1, dims=0)
    first = torch.ones_like(rows, dtype=torch.bool)
    first[1:] = rows[1:] != rows[:-1]
    return torch.where(first[:, None], torch.zeros_like(previous), previous)


class PointCoordinates(nn.Module):
    """`metres`: both sides in metres. `normalized`: divided by the dataset's waypoint scale, which is
    saved with the checkpoint. `increments`: the head regresses each waypoint's step from the previous
    one (the first from the robot at t); the encoder still reads positions, which tell it where it is.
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

    def to_metres(self, head_output: Tensor, previous: Tensor) -> Tensor:
        """PointHead output -> the waypoint in metres; `previous` is the waypoint before it (metres)."""
        if self.mode == "normalized":
            return head_output * self.scale.to(head_output)
        if self.mode == "increments":
            return previous + head_output
        return head_output

    def cumulative_to_metres(self, head_outputs: Tensor) -> Tensor:
        """(B, T, 2) outputs of one pass (`fixed` mode) -> (B, T, 2) waypoints in metres."""
        if self.mode == "increments":
            return head_outputs.cumsum(dim=1)
        return self.to_metres(head_outputs, torch.zeros_like(head_outputs))
