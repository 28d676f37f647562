"""Coordinates written as text (the LLaVA-Video baseline) and a parser that never raises."""

import re

import torch
from torch import Tensor

_NUMBER = r"-?\d+(?:\.\d+)?"
_PAIR = rf"\(\s*({_NUMBER})\s*,\s*({_NUMBER})\s*\)"
_PAIR_RE = re.compile(_PAIR)
_LIST_RE = re.compile(rf"^\s*\[\s*(?:{_PAIR}(?:\s*,\s*{_PAIR})*)?\s*\]\s*$")


def format_point(point: Tensor, decimals: int) -> str:
    x, y = (float(v) for v in point)
    return f"({x:.{decimals}f}, {y:.{decimals}f})"


def format_trajectory(points: Tensor, decimals: int) -> str:
    """(T, 2) -> "[(x1, y1), (x2, y2), ...]" with fixed decimals."""
    return "[" + ", ".join(format_point(p, decimals) for p in points) + "]"


def parse_trajectory(text: str, horizon: int) -> tuple[Tensor, bool]:
    """Read up to `horizon` waypoints from model output.

    Returns (horizon, 2) waypoints and whether the output was well formed with exactly `horizon`
    points. Missing waypoints repeat the last one read (the robot holds position), or the origin.
    """
    well_formed = _LIST_RE.match(text) is not None
    pairs = [(float(x), float(y)) for x, y in _PAIR_RE.findall(text)][:horizon]
    executed = well_formed and len(_PAIR_RE.findall(text)) == horizon
    points = torch.zeros(horizon, 2)
    if pairs:
        points[: len(pairs)] = torch.tensor(pairs)
        points[len(pairs) :] = points[len(pairs) - 1]
    return points, executed
