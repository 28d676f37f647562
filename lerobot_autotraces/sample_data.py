"""A small dataset in the AutoTraces dataset contract, from analytic paths, for smoke runs and tests.

Each episode drives a chain of straight, left and right arcs; every frame shows the road ahead
(drawn in perspective) so that what the camera sees predicts the turn. Usage:

    autotraces-sample-data --output_dir=data/sample --episodes=8 --frames=40
"""

import json
import logging
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import draccus
import numpy as np
from lerobot.datasets import LeRobotDataset

from .dataset_contract import NAVIGATION_METADATA

logger = logging.getLogger(__name__)

IMAGE_SHAPE = (120, 160, 3)
POSE_KEY = "pose"


@dataclass
class SampleDataConfig:
    # Folder to create (must not exist).
    output_dir: Path
    # Repository id stored in the dataset.
    repo_id: str = "local/autotraces_sample"
    # Number of episodes.
    episodes: int = 8
    # Frames per episode (one per second at fps 1).
    frames: int = 40
    # Frames per second (one waypoint per frame).
    fps: int = 1
    # Past waypoints in observation.state.
    history_length: int = 8
    # Goal this many seconds ahead (clamped to the episode end).
    goal_horizon_s: float = 10.0
    # Random seed.
    seed: int = 0
    # Store frames as video (true) or images.
    use_videos: bool = True


def contract_features(history_length: int, use_videos: bool) -> dict:
    """The LeRobotDataset features of the dataset contract (DESIGN.md)."""
    return {
        "observation.images.front": {
            "dtype": "video" if use_videos else "image",
            "shape": IMAGE_SHAPE,
            "names": ["height", "width", "channels"],
        },
        "observation.state": {
            "dtype": "float32",
            "shape": (2 * history_length + 2,),
            "names": [f"{axis}{i}" for i in range(history_length) for axis in "xy"] + ["goal_x", "goal_y"],
        },
        "action": {"dtype": "float32", "shape": (3,), "names": ["dx", "dy", "dyaw"]},
        POSE_KEY: {"dtype": "float32", "shape": (3,), "names": ["x", "y", "yaw"]},
    }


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


def to_frame(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """World points (..., 2) -> the robot frame of `pose` (x forward, y left)."""
    cos, sin = math.cos(pose[2]), math.sin(pose[2])
    d = points - pose[:2]
    return np.stack([cos * d[..., 0] + sin * d[..., 1], -sin * d[..., 0] + cos * d[..., 1]], axis=-1)


def render_road(future: np.ndarray) -> np.ndarray:
    """The road ahead in a pinhole view from 0.5 m height: grey ground, a bright band along `future`."""
    height, width, _ = IMAGE_SHAPE
    image = np.zeros(IMAGE_SHAPE, dtype=np.uint8)
    image[: height // 2] = (170, 200, 230)
    image[height // 2 :] = (70, 90, 70)
    focal, camera_height = 80.0, 0.5
    ahead = future[future[:, 0] > 0.3]
    if len(ahead) >= 1:
        pixels = np.stack(
            [width / 2 - focal * ahead[:, 1] / ahead[:, 0], height / 2 + focal * camera_height / ahead[:, 0]],
            axis=-1,
        )
        polyline = np.concatenate([[[width / 2, height - 1]], pixels]).astype(np.int32)
        cv2.polylines(image, [polyline], False, (230, 230, 230), thickness=9)
    return image


def episode_frames(poses: np.ndarray, history_length: int, goal_steps: int) -> list[dict]:
    """Per-frame contract features from one episode's poses."""
    frames = []
    last = len(poses) - 1
    for t, pose in enumerate(poses):
        past = [poses[max(t - k, 0), :2] for k in range(history_length, 0, -1)]
        goal = poses[min(t + goal_steps, last), :2]
        state = to_frame(np.asarray(past + [goal]), pose).reshape(-1)
        if t < last:
            dxy = to_frame(poses[t + 1, :2], pose)
            dyaw = math.atan2(math.sin(poses[t + 1, 2] - pose[2]), math.cos(poses[t + 1, 2] - pose[2]))
            action = np.array([dxy[0], dxy[1], dyaw])
        else:
            action = np.zeros(3)
        future = to_frame(poses[t + 1 : t + 12, :2], pose) if t < last else np.zeros((0, 2))
        frames.append(
            {
                "observation.images.front": render_road(future),
                "observation.state": state.astype(np.float32),
                "action": action.astype(np.float32),
                POSE_KEY: pose.astype(np.float32),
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
        poses = arc_path(rng, cfg.frames, 1.0 / cfg.fps)
        for frame in episode_frames(poses, cfg.history_length, goal_steps):
            dataset.add_frame({**frame, "task": "Follow the road to the goal."})
        dataset.save_episode()
    dataset.finalize()
    metadata = {
        "history_length": cfg.history_length,
        "waypoint_spacing_s": 1.0 / cfg.fps,
        "goal_horizon_s": cfg.goal_horizon_s,
        "source": "sample",
        "robot": "unicycle",
        "frame": "robot frame at t: x forward, y left, metres; action = SE(2) motion t -> t+1",
    }
    (Path(cfg.output_dir) / NAVIGATION_METADATA).write_text(json.dumps(metadata, indent=2))
    return dataset


@draccus.wrap()
def main(cfg: SampleDataConfig) -> None:
    logging.basicConfig(level=logging.INFO)
    dataset = write_sample_dataset(cfg)
    logger.info(
        "Wrote %d episodes, %d frames to %s", dataset.num_episodes, dataset.num_frames, cfg.output_dir
    )


if __name__ == "__main__":
    main()
