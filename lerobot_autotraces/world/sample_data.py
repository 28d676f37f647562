"""A small dataset in the AutoTraces dataset contract, from analytic paths, for smoke runs and tests.

Each episode drives a chain of straight, left and right arcs; every frame shows the road ahead
(drawn in perspective) so that what the camera sees predicts the turn. Usage:

    autotraces-sample-data --output_dir=data/sample --episodes=8 --frames=40
"""

import logging
import math
from pathlib import Path

import cv2
import numpy as np
from lerobot.datasets import LeRobotDataset

from ..camera import CameraModel
from ..cli import command
from ..dataset_contract import (
    ACTION_KEY,
    IMAGE_KEY,
    IMAGE_SHAPE,
    POSE_KEY,
    STATE_KEY,
    contract_features,
    segment_frames,
    to_frame,
    write_navigation_metadata,
)
from .configuration_world import SampleDataConfig

logger = logging.getLogger(__name__)
# The sample renderer's camera, recorded in meta/navigation.json like a converter's.
CAMERA = CameraModel(fx=80.0, fy=80.0, cx=IMAGE_SHAPE[1] / 2, cy=IMAGE_SHAPE[0] / 2, height_m=0.5)


def arc_path(rng: np.random.Generator, frames: int, dt: float) -> np.ndarray:
    """(frames, 3) poses of a unicycle driving random straight/left/right arcs at ~1 m/s."""
    poses = np.zeros((frames, 3))
    speed, turn_rate, left_in_segment = 1.0, 0.0, 0
    for k in range(1, frames):
        if left_in_segment == 0:
            turn_rate = rng.choice([0.0, 0.25, -0.25]) * rng.uniform(0.6, 1.4)
            speed = rng.uniform(0.8, 1.3)
            left_in_segment = int(rng.integers(3, 8))
        left_in_segment -= 1
        x, y, yaw = poses[k - 1]
        poses[k] = (x + speed * dt * math.cos(yaw), y + speed * dt * math.sin(yaw), yaw + turn_rate * dt)
    return poses


def render_road(future: np.ndarray) -> np.ndarray:
    """The road ahead in a pinhole view from 0.5 m height: grey ground, a bright band along `future`."""
    height, width, _ = IMAGE_SHAPE
    image = np.zeros(IMAGE_SHAPE, dtype=np.uint8)
    image[: height // 2] = (170, 200, 230)
    image[height // 2 :] = (70, 90, 70)
    pixels = CAMERA.project_ahead(future, near_m=0.3)
    if len(pixels) >= 1:
        polyline = np.concatenate([[[width / 2, height - 1]], pixels]).astype(np.int32)
        cv2.polylines(image, [polyline], False, (230, 230, 230), thickness=9)
    return image


def episode_frames(poses: np.ndarray, history_length: int, goal_steps: int) -> list[dict]:
    """Per-frame contract features from one episode's K poses: K-1 frames, every action a real motion
    (the final pose only ends the last one, and can be the goal), as the converters write them."""
    states, actions, frame_poses = segment_frames(poses, history_length, goal_steps)
    frames = []
    for t in range(len(actions)):
        future = to_frame(poses[t + 1 : t + 12, :2], poses[t])
        frames.append(
            {
                IMAGE_KEY: render_road(future),
                STATE_KEY: states[t],
                ACTION_KEY: actions[t],
                POSE_KEY: frame_poses[t],
            }
        )
    return frames


def write_sample_dataset(cfg: SampleDataConfig) -> LeRobotDataset:
    """Write the dataset and its navigation metadata; returns the finalised dataset."""
    rng = np.random.default_rng(cfg.seed)
    dataset = LeRobotDataset.create(
        repo_id=cfg.repo_id,
        fps=cfg.fps,
        features=contract_features(cfg.history_length, cfg.use_videos),
        root=cfg.output_dir,
        robot_type="unicycle",
        use_videos=cfg.use_videos,
    )
    goal_steps = max(1, round(cfg.goal_horizon_s * cfg.fps))
    for _ in range(cfg.episodes):
        poses = arc_path(rng, cfg.frames + 1, 1.0 / cfg.fps)
        for frame in episode_frames(poses, cfg.history_length, goal_steps):
            dataset.add_frame({**frame, "task": "Follow the road to the goal."})
        dataset.save_episode()
    dataset.finalize()
    write_navigation_metadata(
        cfg.output_dir,
        history_length=cfg.history_length,
        fps=cfg.fps,
        goal_horizon_s=cfg.goal_horizon_s,
        goal_horizon_steps=goal_steps,
        source="sample",
        robot="unicycle",
        camera=CAMERA.to_navigation(),
    )
    return dataset


@command("autotraces-sample-data", bad_input=(FileExistsError, ValueError))
def main(cfg: SampleDataConfig) -> None:
    if Path(cfg.output_dir).exists():
        kind = "folder" if Path(cfg.output_dir).is_dir() else "file"
        raise FileExistsError(f"--output_dir={cfg.output_dir} is an existing {kind}: give a new folder.")
    dataset = write_sample_dataset(cfg)
    logger.info(
        "Wrote %d episodes, %d frames to %s", dataset.num_episodes, dataset.num_frames, cfg.output_dir
    )


if __name__ == "__main__":
    main()
