"""A top-down view centred on the robot (north up): obstacles, people, the path driven, the goals and the
goal the policy is given. Beside the camera frame it makes lerobot-eval's rollout videos readable."""

import math

import cv2
import numpy as np

from lerobot_autotraces.world.scenes import Scene
from lerobot_autotraces.world.shapes import Obstacle

_BACKGROUND, _OUTSIDE, _OBSTACLE = (235, 235, 230), (120, 120, 120), (90, 90, 95)
_PERSON, _ROBOT, _PATH = (220, 120, 40), (40, 90, 220), (40, 160, 220)
_GOAL, _SUBGOAL, _DONE = (30, 160, 60), (200, 40, 160), (170, 210, 170)
_TEXT = cv2.FONT_HERSHEY_SIMPLEX


def footprint(obstacle: Obstacle) -> np.ndarray:
    """Counter-clockwise footprint polygon (N, 2) of a box or cylinder, in metres."""
    centre = np.asarray(obstacle.center)
    if obstacle.shape == "cylinder":
        angles = np.linspace(0, 2 * math.pi, 16, endpoint=False)
        return centre + obstacle.size[0] * np.stack([np.cos(angles), np.sin(angles)], 1)
    hx, hy = obstacle.size
    c, s = math.cos(obstacle.angle), math.sin(obstacle.angle)
    return np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]]) @ np.array([[c, s], [-s, c]]) + centre


class TopDownView:
    """Draws one scene from above; built once per episode, then called per frame."""

    def __init__(self, scene: Scene, size: tuple[int, int] = (320, 240), px_per_m: float = 12.0) -> None:
        self.scene, self.size, self.px_per_m = scene, size, px_per_m
        xmin, ymin, xmax, ymax = scene.bounds
        self.floor = np.array([[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax]])
        self.footprints = [footprint(o) for o in scene.obstacles]

    def __call__(
        self,
        pose: np.ndarray,
        path: np.ndarray,
        people: np.ndarray,
        people_radii: np.ndarray,
        robot_radius: float,
        goals_reached: int,
        subgoal: np.ndarray,
        time_s: float,
    ) -> np.ndarray:
        """The (height, width, 3) uint8 view around `pose`, with `path` (n, 2) driven so far."""
        width, height = self.size
        centre, scale = np.asarray(pose[:2], np.float64), self.px_per_m

        def pixels(points) -> np.ndarray:
            offset = (np.asarray(points, np.float64) - centre) * scale
            return np.round(np.stack([width / 2 + offset[..., 0], height / 2 - offset[..., 1]], -1)).astype(
                np.int32
            )

        def point(p) -> tuple[int, int]:
            u, v = pixels(p)
            return int(u), int(v)

        image = np.full((height, width, 3), _OUTSIDE, np.uint8)
        cv2.fillConvexPoly(image, pixels(self.floor), _BACKGROUND)
        for polygon in self.footprints:
            cv2.fillConvexPoly(image, pixels(polygon), _OBSTACLE)
        if len(path) > 1:
            cv2.polylines(image, [pixels(path)], False, _PATH, 1, cv2.LINE_AA)
        for k, goal in enumerate(self.scene.robot_goals):
            cv2.drawMarker(image, point(goal), _DONE if k < goals_reached else _GOAL, cv2.MARKER_CROSS, 10, 2)
        cv2.circle(image, point(subgoal), 5, _SUBGOAL, 1, cv2.LINE_AA)
        for person, radius in zip(people, people_radii, strict=True):
            cv2.circle(image, point(person), max(2, round(radius * scale)), _PERSON, -1)
        cv2.circle(image, point(centre), max(2, round(robot_radius * scale)), _ROBOT, -1, cv2.LINE_AA)
        nose = centre + 1.5 * robot_radius * np.array([math.cos(pose[2]), math.sin(pose[2])])
        cv2.line(image, point(centre), point(nose), (255, 255, 255), 2, cv2.LINE_AA)
        cv2.putText(image, f"t={time_s:.0f}s", (4, 14), _TEXT, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        return image
