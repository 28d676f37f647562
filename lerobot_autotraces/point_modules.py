"""PointEncoder and PointHead: the bridge between metric waypoints and the LLM's hidden space."""

import math

import torch
from torch import Tensor, nn


class SinusoidalPointEncoding(nn.Module):
    """Transformer-style sin/cos features of each coordinate at geometric wavelengths (no parameters)."""

    def __init__(self, num_frequencies: int, max_wavelength: float, min_wavelength: float = 0.01):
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


class PointEncoder(nn.Module):
    """(x, y) in metres -> one input embedding of the LLM (the embedding of a `<point>` token)."""

    def __init__(self, hidden_size: int, mlp_hidden: int, num_frequencies: int, max_wavelength: float):
        super().__init__()
        self.encoding = SinusoidalPointEncoding(num_frequencies, max_wavelength)
        self.mlp = nn.Sequential(
            nn.Linear(self.encoding.out_features, mlp_hidden),
            nn.GELU(),
            nn.Linear(mlp_hidden, hidden_size),
        )

    def forward(self, points: Tensor) -> Tensor:
        return self.mlp(self.encoding(points).to(self.mlp[0].weight.dtype))


class PointHead(nn.Module):
    """LLM hidden state -> (x, y) in metres of the waypoint that hidden state predicts."""

    def __init__(self, hidden_size: int, mlp_hidden: int):
        super().__init__()
        self.mlp = nn.Sequential(
            nn.Linear(hidden_size, mlp_hidden),
            nn.GELU(),
            nn.Linear(mlp_hidden, 2),
        )

    def forward(self, hidden: Tensor) -> Tensor:
        return self.mlp(hidden.to(self.mlp[0].weight.dtype)).float()
