"""Meta-actions (paper 3.3): a sliding window over the future path labels each stretch S, L or R.

Labels are taken per fixed arc length, from the heading change over a fixed arc-length window,
so the sequence depends on the path's shape only: not on its sampling rate or starting pose.
"""

from dataclasses import dataclass
from itertools import groupby

import numpy as np

STRAIGHT, LEFT, RIGHT = "S", "L", "R"


@dataclass(frozen=True)
class MetaActionConfig:
    # Arc length covered by one label, metres.
    segment_m: float = 1.0
    # Arc length of the window whose heading change gives a label's curvature, metres.
    window_m: float = 2.0
    # |curvature| above this (rad/m; 0.15 = turning radius under ~6.7 m) is a turn.
    curvature_threshold: float = 0.15
    # Paths shorter than this are one straight label (the robot barely moves).
    min_length_m: float = 0.25


def _heading_along(points: np.ndarray, arc: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Unwrapped heading of the polyline segment at arc positions `at`."""
    deltas = np.diff(points, axis=0)
    headings = np.unwrap(np.arctan2(deltas[:, 1], deltas[:, 0]))
    segment = np.clip(np.searchsorted(arc, at, side="right") - 1, 0, len(headings) - 1)
    return headings[segment]


def _path(waypoints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The path from the robot (origin) through `waypoints`, without repeated points, and its arc length."""
    points = np.concatenate([np.zeros((1, 2)), np.asarray(waypoints, dtype=np.float64).reshape(-1, 2)])
    step = np.linalg.norm(np.diff(points, axis=0), axis=1)
    points = points[np.concatenate([[True], step > 1e-9])]
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    return points, arc


def _label_centres(total: float, config: MetaActionConfig) -> np.ndarray:
    count = max(1, int(round(total / config.segment_m)))
    return (np.arange(count) + 0.5) * total / count


def meta_actions(waypoints: np.ndarray, config: MetaActionConfig = MetaActionConfig()) -> list[str]:
    """Labels along `waypoints` (N, 2), robot frame at t; the path starts at the robot (origin)."""
    points, arc = _path(waypoints)
    total = arc[-1]
    if total < config.min_length_m or len(points) < 2:
        return [STRAIGHT]
    centres = _label_centres(total, config)
    start = np.clip(centres - config.window_m / 2, 0.0, total)
    end = np.clip(centres + config.window_m / 2, 0.0, total)
    turned = _heading_along(points, arc, end - 1e-9) - _heading_along(points, arc, start)
    curvature = turned / np.maximum(end - start, 1e-9)
    return [
        LEFT if k > config.curvature_threshold else RIGHT if k < -config.curvature_threshold else STRAIGHT
        for k in curvature
    ]


def label_positions(waypoints: np.ndarray, config: MetaActionConfig = MetaActionConfig()) -> np.ndarray:
    """(len(labels), 2) points where each label of `meta_actions(waypoints, config)` sits (to draw it)."""
    points, arc = _path(waypoints)
    total = arc[-1]
    if total < config.min_length_m or len(points) < 2:
        return points[-1:].copy()
    centres = _label_centres(total, config)
    return np.stack([np.interp(centres, arc, points[:, 0]), np.interp(centres, arc, points[:, 1])], axis=-1)


def run_length(labels: list[str]) -> str:
    """Compact form: ["S", "S", "L"] -> "S2 L1"."""
    return " ".join(f"{label}{len(list(group))}" for label, group in groupby(labels))


def dominant_motion(labels: list[str]) -> str:
    """One word per path for case selection: straight, left, right or zigzag (both turns)."""
    turns = set(labels) - {STRAIGHT}
    if turns == {LEFT, RIGHT}:
        return "zigzag"
    if turns == {LEFT}:
        return "left"
    if turns == {RIGHT}:
        return "right"
    return "straight"
