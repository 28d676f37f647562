"""The dataset contract (README: the task and the dataset contract): what converters write, policies check."""

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from .configuration_autotraces import AutoTracesConfig

logger = logging.getLogger(__name__)

# Written by the converters next to LeRobot's own meta/info.json.
NAVIGATION_METADATA = Path("meta") / "navigation.json"
IMAGE_KEY = "observation.images.front"
# (height, width, channels) of the GNM convention: 160x120 after a centre crop to 4:3.
IMAGE_SHAPE = (120, 160, 3)
# The raw odometry pose (x, y, yaw); not `observation.*`, so no policy takes it as an input.
POSE_KEY = "pose"
FRAME_CONVENTION = "robot frame at t: x forward, y left, metres; action = SE(2) motion t -> t+1"
# Written since the contract stopped giving an episode's last frame an invented zero action.
EPISODE_END_CONVENTION = "an episode's final pose is no frame: it ends the last frame's action (real motion)"


def contract_features(
    history_length: int, use_videos: bool, image_shape: tuple[int, int, int] = IMAGE_SHAPE
) -> dict:
    """The LeRobotDataset features of the dataset contract."""
    return {
        IMAGE_KEY: {
            "dtype": "video" if use_videos else "image",
            "shape": tuple(image_shape),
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


def to_frame(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """World points (..., 2) -> the robot frame of `pose` (..., 3) (x forward, y left); `pose` broadcasts."""
    cos, sin = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    d = points - pose[..., :2]
    return np.stack([cos * d[..., 0] + sin * d[..., 1], -sin * d[..., 0] + cos * d[..., 1]], axis=-1)


def write_navigation_metadata(
    root: str | Path,
    *,
    history_length: int,
    fps: float,
    goal_horizon_s: float,
    goal_horizon_steps: int,
    source: str,
    robot: str,
    **extra,
) -> None:
    """Record what `observation.state` and `action` mean, for the policy's checks and for readers.

    `goal_horizon_steps` is the frames from t to its goal before the clamp to the episode's final pose.
    """
    metadata = {
        "history_length": history_length,
        "waypoint_spacing_s": 1.0 / fps,
        "fps": fps,
        "goal_horizon_s": goal_horizon_s,
        "goal_horizon_steps": goal_horizon_steps,
        "source": source,
        "robot": robot,
        "frame": FRAME_CONVENTION,
        "episode_end": EPISODE_END_CONVENTION,
        **extra,
    }
    (Path(root) / NAVIGATION_METADATA).write_text(json.dumps(metadata, indent=2))


def read_navigation_metadata(root: str | Path) -> dict[str, Any] | None:
    """The converters' record of history length, waypoint spacing, goal horizon, source and frames."""
    path = Path(root) / NAVIGATION_METADATA
    if not path.is_file():
        return None
    return json.loads(path.read_text())


def apply_dataset_metadata(config: AutoTracesConfig, dataset_meta: Any | None) -> None:
    """Fill the dataset's frame rate into the config and check the converters' metadata against it."""
    if dataset_meta is None:
        return
    config.dataset_fps = float(dataset_meta.fps)
    navigation = read_navigation_metadata(dataset_meta.root) if getattr(dataset_meta, "root", None) else None
    if navigation is None:
        logger.warning(
            "Dataset %s has no %s: taking history_length=%d from observation.state and one waypoint "
            "every %.3g s from its fps.",
            getattr(dataset_meta, "repo_id", "?"),
            NAVIGATION_METADATA,
            config.history_length,
            1.0 / config.dataset_fps,
        )
        return
    history = navigation.get("history_length")
    if history is not None and int(history) != config.history_length:
        raise ValueError(
            f"The dataset's {NAVIGATION_METADATA} says history_length={history}, but observation.state "
            f"holds {config.history_length} past waypoints."
        )
    spacing = navigation.get("waypoint_spacing_s")
    if spacing is not None and abs(float(spacing) * config.dataset_fps - 1.0) > 1e-6:
        raise ValueError(
            f"The dataset's {NAVIGATION_METADATA} says waypoint_spacing_s={spacing}, but its fps is "
            f"{config.dataset_fps}: the contract stores one waypoint per frame."
        )
    goal_steps = navigation.get("goal_horizon_steps")
    if goal_steps is None and navigation.get("goal_horizon_s") is not None:
        goal_steps = round(float(navigation["goal_horizon_s"]) * config.dataset_fps)
    longest = max(config.train_horizon_range[1], config.inference_horizon)
    if goal_steps is not None and int(goal_steps) <= longest:
        logger.warning(
            "The dataset's goal lies %d steps ahead, not further than the horizon T=%d the policy is "
            "trained or asked for: the goal can be the last target itself (a given answer, not a "
            "destination). Convert with a longer --goal_horizon_s.",
            int(goal_steps),
            longest,
        )
