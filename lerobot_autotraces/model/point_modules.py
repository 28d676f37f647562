"""PointEncoder and PointHead: the bridge between metric waypoints and the LLM's hidden space."""

import math

import torch
from torch import Tensor, nn


class SinusoidalPointEncoding(nn.Module):
    """Transformer-style sin/cos features of each coordinate at geometric wavelengths (no parameters)."""

    def __init__(self, num_frequencies: int, max_wavelength: float, min_wavelength: float):
        super().__init__()
        exponents = torch.linspace(0.0, 1.0, num_frequencies)
        wavelengths = min_wavelength * (max_wavelength / min_wavelength) ** exponents
        self.register_buffer("angular_frequencies", 2 * math.pi / wavelengths, persistent=False)

    @property
    def out_features(self) -> int:
        return 4 * self.angular_frequencies.numel()

    def forward(self, points: Tensor) -> Tensor:
        phases = points.unsqueeze(-1).float() * self.angular_frequencies  # (..., 2, F)
        features = torch.cat([phases.sin(), phases.cos()], dim=-1)  # (..., 2, 2F)
        return features.flatten(-2)


def answer_point_times(index: Tensor, horizon: Tensor) -> tuple[Tensor, Tensor]:
    """(step, remaining) of the index-th (1-based) of `horizon` answer waypoints, both known."""
    times = torch.stack([index, horizon - index], dim=-1).float()
    return times, torch.ones_like(times, dtype=torch.bool)


class WaypointTimeEncoding(nn.Module):
    """Sin/cos features of a waypoint's time step and of how many answer waypoints are still to come.

    The countdown is the length-difference encoding of Takase & Okazaki (2019): with it the end of an
    answer of T points is a local feature instead of a count the LLM must keep over T identical tokens.
    A quantity that does not apply (the goal's step, a history waypoint's countdown) is zeroed, and a
    flag per quantity tells the two apart.
    """

    def __init__(self, longest: int, num_frequencies: int = 8):
        super().__init__()
        wavelengths = 2.0 * (2.0 * longest) ** torch.linspace(0.0, 1.0, num_frequencies)
        self.register_buffer("angular_frequencies", 2 * math.pi / wavelengths, persistent=False)

    @property
    def out_features(self) -> int:
        return 2 * (2 * self.angular_frequencies.numel() + 1)

    def forward(self, times: Tensor, known: Tensor) -> Tensor:
        phases = torch.where(known, times.float(), 0.0).unsqueeze(-1) * self.angular_frequencies
        waves = torch.cat([phases.sin(), phases.cos()], dim=-1) * known.unsqueeze(-1)
        return torch.cat([waves, known.unsqueeze(-1).float()], dim=-1).flatten(-2)


class PointEncoder(nn.Module):
    """(x, y) in metres, and optionally the waypoint's timing, -> the input embedding of its `<point>`."""

    def __init__(
        self,
        hidden_size: int,
        mlp_hidden: int,
        num_frequencies: int,
        max_wavelength: float,
        min_wavelength: float,
        longest_answer: int | None = None,
    ):
        super().__init__()
        self.encoding = SinusoidalPointEncoding(num_frequencies, max_wavelength, min_wavelength)
        self.time_encoding = WaypointTimeEncoding(longest_answer) if longest_answer else None
        in_features = self.encoding.out_features + (
            self.time_encoding.out_features if self.time_encoding is not None else 0
        )
        self.mlp = nn.Sequential(
            nn.Linear(in_features, mlp_hidden),
            nn.GELU(),
            nn.Linear(mlp_hidden, hidden_size),
        )

    def forward(
        self, points: Tensor, times: Tensor | None = None, times_known: Tensor | None = None
    ) -> Tensor:
        features = self.encoding(points)
        if self.time_encoding is not None:
            if times is None or times_known is None:
                raise ValueError("This PointEncoder encodes waypoint timing: pass times and times_known.")
            features = torch.cat([features, self.time_encoding(times, times_known)], dim=-1)
        return self.mlp(features.to(self.mlp[0].weight.dtype))


class PointHead(nn.Module):
    """LLM hidden state -> (x, y) in metres of the waypoint that hidden state predicts."""

    def __init__(self, hidden_size: int, mlp_hidden: int, input_norm: bool = False):
        super().__init__()
        # What tells samples apart in that state is small beside what they share: normalised, the head
        # reads it in a few hundred samples instead of tens of thousands.
        self.input_norm = nn.LayerNorm(hidden_size) if input_norm else nn.Identity()
        self.mlp = nn.Sequential(
            nn.Linear(hidden_size, mlp_hidden),
            nn.GELU(),
            nn.Linear(mlp_hidden, 2),
        )

    def forward(self, hidden: Tensor) -> Tensor:
        return self.mlp(self.input_norm(hidden.to(self.mlp[0].weight.dtype))).float()
