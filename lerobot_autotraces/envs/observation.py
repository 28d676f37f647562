"""Observations exactly as the dataset contract stores them, so a policy trained on converted world data
runs unchanged: the camera frame the converter would write for the same pose, and `observation.state`.
"""

import numpy as np

from lerobot_autotraces.dataset_contract import crop_and_resize, to_frame
from lerobot_autotraces.world.configuration_world import format_camera
from lerobot_autotraces.world.render import Renderer
from lerobot_autotraces.world.scenes import Scene


class ContractCamera:
    """The front camera of a converted `autotraces-world` recording: the raw format's camera (native size,
    field of view, the robot's mount height) rendered at full size, then the converter's own centre crop
    and resize. Only the raw files' JPEG and the dataset's video coding are left out."""

    def __init__(self, scene: Scene, raw_format: str, robot: str, image_size: tuple[int, int]) -> None:
        self.renderer = Renderer(scene, format_camera(raw_format, robot))
        self.image_size = image_size

    def __call__(self, pose: np.ndarray, people: np.ndarray, headings: np.ndarray) -> np.ndarray:
        """The (height, width, 3) uint8 frame seen from `pose` (x, y, yaw)."""
        return crop_and_resize(self.renderer.render(pose, people, headings), *self.image_size)


def contract_state(poses: np.ndarray, history_length: int, goal: np.ndarray) -> np.ndarray:
    """`observation.state` (2L+2,) at the last of `poses` (one per policy step, the first the start): the
    L poses before it, indices before the start clamped to the start (as the converter clamps them to an
    episode's first pose), then `goal`, all in the robot frame of the last pose."""
    now = len(poses) - 1
    past = np.maximum(now + np.arange(-history_length, 0), 0)
    points = np.concatenate([poses[past, :2], np.asarray(goal, np.float64)[None]])
    return to_frame(points, poses[now]).reshape(-1).astype(np.float32)
