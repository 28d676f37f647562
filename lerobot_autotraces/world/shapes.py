"""Static obstacles (upright boxes and cylinders) and the exact distance queries that planning needs."""

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

RGB = tuple[int, int, int]


@dataclass(frozen=True)
class Obstacle:
    """An upright box or cylinder standing on the floor."""

    # What it is ("wall", "facade", "crate", "pillar", ...): walls and facades get panels when rendered.
    kind: str
    # "box" (a rotated rectangle footprint) or "cylinder" (a circle).
    shape: Literal["box", "cylinder"]
    # Footprint centre (x, y) in metres.
    center: tuple[float, float]
    # Box: half extents along its own axes (m); cylinder: (radius, radius).
    size: tuple[float, float]
    # Height above the floor (m).
    height: float
    # Surface colour (RGB).
    colour: RGB
    # Box rotation about the vertical axis (radians, counter-clockwise).
    angle: float = 0.0


def box(kind: str, center, size, height: float, colour: RGB, angle: float = 0.0) -> Obstacle:
    """A box obstacle (plain floats, so scenes compare and serialise cleanly)."""
    return Obstacle(kind, "box", _pair(center), _pair(size), float(height), colour, float(angle))


def cylinder(kind: str, center, radius: float, height: float, colour: RGB) -> Obstacle:
    """A cylinder obstacle."""
    return Obstacle(kind, "cylinder", _pair(center), (float(radius), float(radius)), float(height), colour)


def _pair(values) -> tuple[float, float]:
    return float(values[0]), float(values[1])


class ObstacleField:
    """A scene's obstacles and walkable bounds packed into arrays, so queries over many points are vectorised.

    Leaving the bounds counts as touching an obstacle, so open scenes (a street) need no invisible walls.
    """

    def __init__(self, obstacles: Sequence[Obstacle], bounds: tuple[float, float, float, float]) -> None:
        boxes = [o for o in obstacles if o.shape == "box"]
        circles = [o for o in obstacles if o.shape == "cylinder"]
        self.bounds = np.asarray(bounds, dtype=np.float64)
        self.box_center = np.array([o.center for o in boxes], dtype=np.float64).reshape(-1, 2)
        self.box_half = np.array([o.size for o in boxes], dtype=np.float64).reshape(-1, 2)
        angles = np.array([o.angle for o in boxes], dtype=np.float64)
        self.box_cos, self.box_sin = np.cos(angles), np.sin(angles)
        self.circle_center = np.array([o.center for o in circles], dtype=np.float64).reshape(-1, 2)
        self.circle_radius = np.array([o.size[0] for o in circles], dtype=np.float64)

    @property
    def count(self) -> int:
        return len(self.box_center) + len(self.circle_center)

    def _box_terms(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Points in each box's own frame (N, B, 2), where the box is [-half, half]; per-axis excess over the
        half extents; signed distance (N, B)."""
        rel = p[:, None, :] - self.box_center[None]
        cos, sin = self.box_cos[None], self.box_sin[None]
        local = np.stack([cos * rel[..., 0] + sin * rel[..., 1], -sin * rel[..., 0] + cos * rel[..., 1]], -1)
        excess = np.abs(local) - self.box_half[None]
        distance = np.linalg.norm(np.maximum(excess, 0.0), axis=-1) + np.minimum(excess.max(-1), 0.0)
        return local, excess, distance

    def distances(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance (N, K) from each point to each obstacle's surface (negative inside) and the unit
        direction (N, K, 2) pointing away from it, for the K = `count` obstacles (boxes first)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        local, excess, box_distance = self._box_terms(p)
        # Away from the nearest surface point: the clamped offset outside, the nearest face's normal inside.
        offset = local - np.clip(local, -self.box_half[None], self.box_half[None])
        face = np.where((excess[..., 0] > excess[..., 1])[..., None], [1.0, 0.0], [0.0, 1.0])
        local_dir = np.where((box_distance > 0)[..., None], offset, face * np.sign(local + 1e-12))
        cos, sin = self.box_cos[None], self.box_sin[None]
        box_dir = np.stack(
            [
                cos * local_dir[..., 0] - sin * local_dir[..., 1],
                sin * local_dir[..., 0] + cos * local_dir[..., 1],
            ],
            -1,
        )
        circle_dir = p[:, None, :] - self.circle_center[None]
        circle_distance = np.linalg.norm(circle_dir, axis=-1) - self.circle_radius[None]
        distance = np.concatenate([box_distance, circle_distance], axis=1)
        direction = np.concatenate([box_dir, circle_dir], axis=1)
        return distance, direction / np.maximum(np.linalg.norm(direction, axis=-1, keepdims=True), 1e-12)

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Distance (N,) from each point to the nearest obstacle or bound (negative inside one / outside)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        xmin, ymin, xmax, ymax = self.bounds
        nearest = np.minimum.reduce([p[:, 0] - xmin, xmax - p[:, 0], p[:, 1] - ymin, ymax - p[:, 1]])
        if len(self.box_center):
            nearest = np.minimum(nearest, self._box_terms(p)[2].min(axis=1))
        if len(self.circle_center):
            circles = np.linalg.norm(p[:, None, :] - self.circle_center[None], axis=-1) - self.circle_radius
            nearest = np.minimum(nearest, circles.min(axis=1))
        return nearest


class GridMap:
    """Values on a regular grid over the bounds, read back at any point by bilinear interpolation (points
    outside take the nearest edge value): planning queries thousands of points per step, far more than exact
    per-obstacle distances allow."""

    def __init__(self, origin: tuple[float, float], resolution: float, values: np.ndarray) -> None:
        self.origin, self.resolution, self.values = np.asarray(origin, np.float64), resolution, values

    @classmethod
    def clearance(cls, field: ObstacleField, resolution: float, chunk: int = 20_000) -> "GridMap":
        """`field.clearance` sampled every `resolution` metres over its bounds."""
        points = grid_points(field.bounds, resolution)
        flat = points.reshape(-1, 2)
        values = np.concatenate([field.clearance(flat[i : i + chunk]) for i in range(0, len(flat), chunk)])
        return cls(field.bounds[:2], resolution, values.reshape(points.shape[:2]))

    def __call__(self, points: np.ndarray) -> np.ndarray:
        cell = (np.asarray(points) - self.origin) / self.resolution
        rows, cols = self.values.shape
        c = np.clip(cell[..., 0], 0, cols - 1.000001)
        r = np.clip(cell[..., 1], 0, rows - 1.000001)
        c0, r0 = c.astype(np.intp), r.astype(np.intp)
        fc, fr = c - c0, r - r0
        v = self.values
        top = v[r0, c0] * (1 - fc) + v[r0, c0 + 1] * fc
        bottom = v[r0 + 1, c0] * (1 - fc) + v[r0 + 1, c0 + 1] * fc
        return top * (1 - fr) + bottom * fr


def grid_points(bounds, resolution: float) -> np.ndarray:
    """(rows, cols, 2) points every `resolution` metres from (xmin, ymin), covering the bounds."""
    xmin, ymin, xmax, ymax = bounds
    xs = xmin + resolution * np.arange(int(np.ceil((xmax - xmin) / resolution - 1e-9)) + 1)
    ys = ymin + resolution * np.arange(int(np.ceil((ymax - ymin) / resolution - 1e-9)) + 1)
    return np.stack(np.meshgrid(xs, ys), -1)
