"""The dataset contract (docs/dataset_contract.md): the feature keys, how `observation.state` and `action`
derive from poses, the camera image, and meta/navigation.json. Every writer (converters, the world's
environment, `autotraces-sample-data`) and every reader (the policy, the evaluator, CoT) uses this module,
which imports nothing of the project, so any part can depend on it.
"""

import json
import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE

# Written by the converters next to LeRobot's own meta/info.json.
NAVIGATION_METADATA = Path("meta") / "navigation.json"
# Written by the converters too: each episode's recording (file and time span), one JSON line per episode.
EPISODE_SOURCES = Path("meta") / "episode_sources.jsonl"
STATE_KEY = OBS_STATE
ACTION_KEY = ACTION
IMAGE_KEY = f"{OBS_IMAGES}.front"
# (height, width, channels) of the GNM convention: 160x120 after a centre crop to 4:3.
IMAGE_SHAPE = (120, 160, 3)
# The raw odometry pose (x, y, yaw); not `observation.*`, so no policy takes it as an input.
POSE_KEY = "pose"
FRAME_CONVENTION = "robot frame at t: x forward, y left, metres; action = SE(2) motion t -> t+1"
# Written since the contract stopped giving an episode's last frame an invented zero action.
EPISODE_END_CONVENTION = "an episode's final pose is no frame: it ends the last frame's action (real motion)"
# What readers take from meta/navigation.json, and what each must be when present (null = not recorded).
NAVIGATION_WHOLE_FIELDS = ("history_length", "goal_horizon_steps")
NAVIGATION_NUMBER_FIELDS = ("fps", "waypoint_spacing_s", "goal_horizon_s")
# The `camera` entry: a pinhole's intrinsics (pixels) and height above the ground (m).
CAMERA_FIELDS = ("fx", "fy", "cx", "cy", "height_m")


class NavigationMetadataError(ValueError):
    """meta/navigation.json is not what the contract writes; the message names the file and the field."""


class EpisodeSourcesError(ValueError):
    """meta/episode_sources.jsonl is not what the converters write; the message names the file and line."""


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
        STATE_KEY: {
            "dtype": "float32",
            "shape": (2 * history_length + 2,),
            "names": [f"{axis}{i}" for i in range(history_length) for axis in "xy"] + ["goal_x", "goal_y"],
        },
        ACTION_KEY: {"dtype": "float32", "shape": (3,), "names": ["dx", "dy", "dyaw"]},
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
    """The converters' record of history length, waypoint spacing, goal horizon, source and frames (None
    when the dataset has none), checked before anyone reads it: NavigationMetadataError names the file
    and the field when it is no JSON object or a field the readers use has the wrong type."""
    path = Path(root) / NAVIGATION_METADATA
    if not path.is_file():
        return None
    fix = "rewrite it or convert the dataset again"
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise NavigationMetadataError(f"{path} cannot be read as text ({err}): {fix}.") from err
    if not text.strip():
        raise NavigationMetadataError(f"{path} is empty: {fix}.")
    try:
        navigation = json.loads(text)
    except json.JSONDecodeError as err:
        raise NavigationMetadataError(f"{path} is not valid JSON ({err}): {fix}.") from err
    if not isinstance(navigation, dict):
        raise NavigationMetadataError(
            f"{path} holds a JSON {type(navigation).__name__}, not an object of named fields: {fix}."
        )
    problem = navigation_problem(navigation)
    if problem is not None:
        raise NavigationMetadataError(f"{path}: {problem}; {fix}.")
    return navigation


def read_episode_sources(root: str | Path) -> list[dict[str, Any]] | None:
    """Each episode's entry of `root`'s meta/episode_sources.jsonl in file order (None without the file).

    Every entry must be a JSON object with a whole `episode_index`: readers key on it.
    """
    path = Path(root) / EPISODE_SOURCES
    if not path.is_file():
        return None
    entries = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            entry = json.loads(line)
        except ValueError as error:
            raise EpisodeSourcesError(f"{path}, line {number}: not JSON ({error})") from None
        index = entry.get("episode_index") if isinstance(entry, dict) else None
        if not isinstance(index, int) or isinstance(index, bool):
            raise EpisodeSourcesError(f"{path}, line {number}: not an object with a whole `episode_index`")
        entries.append(entry)
    return entries


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def navigation_problem(navigation: dict[str, Any]) -> str | None:
    """What is wrong with the fields of a navigation.json that readers use (None: nothing)."""
    for name in NAVIGATION_WHOLE_FIELDS:
        value = navigation.get(name)
        if value is not None and not (_is_number(value) and float(value).is_integer() and value >= 0):
            return f"{name} is {value!r}, not a whole number >= 0"
    for name in NAVIGATION_NUMBER_FIELDS:
        value = navigation.get(name)
        if value is not None and not (_is_number(value) and value >= 0):
            return f"{name} is {value!r}, not a finite number >= 0"
    camera = navigation.get("camera")
    if camera is None:
        return None
    if not isinstance(camera, dict):
        return f"camera is {camera!r}, not an object of {', '.join(CAMERA_FIELDS)}"
    for name in CAMERA_FIELDS:
        value = camera.get(name)
        if value is not None and not _is_number(value):
            return f"camera.{name} is {value!r}, not a finite number"
    return None


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Angles in [-pi, pi)."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


def robot_frame_states(
    poses: np.ndarray, history_length: int, goal_steps: int, lead: np.ndarray | None = None
) -> np.ndarray:
    """`observation.state` (K, 2L+2): waypoints t-L..t-1 then the goal t+goal_steps, in the frame at t.

    The history reads `lead` (M, 3), poses at the same rate before the segment's first (the odometry a
    recording holds before its first image), where it reaches back; earlier indices clamp to the first
    pose there is, and the goal clamps to the last pose, so every frame carries the same layout without
    padding.
    """
    lead = np.zeros((0, 3)) if lead is None else np.asarray(lead, dtype=np.float64).reshape(-1, 3)
    joined = np.concatenate([lead, poses])
    t = np.arange(len(poses)) + len(lead)
    past = np.maximum(t[:, None] + np.arange(-history_length, 0)[None, :], 0)
    goal = np.minimum(t + goal_steps, len(joined) - 1)
    points = np.concatenate([joined[past, :2], joined[goal, None, :2]], axis=1)
    return to_frame(points, poses[:, None, :]).reshape(len(poses), -1).astype(np.float32)


def step_actions(poses: np.ndarray) -> np.ndarray:
    """`action` (K-1, 3): the SE(2) motion (dx, dy, dyaw) from pose t to pose t+1 in the frame at t.

    One row fewer than poses: the last pose only ends the motion before it, so no action is invented
    for it (a zero row would read as a real "stand still" target to stock ACT / Diffusion).
    """
    actions = np.empty((max(len(poses) - 1, 0), 3))
    actions[:, :2] = to_frame(poses[1:, :2], poses[:-1])
    actions[:, 2] = wrap_angle(poses[1:, 2] - poses[:-1, 2])
    return actions.astype(np.float32)


def segment_frames(
    poses: np.ndarray, history_length: int, goal_steps: int, lead: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The K-1 frames of a segment of K poses: (`observation.state`, `action`, `pose`) rows.

    States and goals are computed from all K poses (a goal may be the final pose); the final pose is
    not a frame of its own: it is where the last frame's action ends.
    """
    states = robot_frame_states(poses, history_length, goal_steps, lead)[:-1]
    return states, step_actions(poses), poses[:-1].astype(np.float32)


def crop_and_resize(image: np.ndarray, width: int, height: int) -> np.ndarray:
    """Centre-crop to the aspect of (width, height), 4:3 by default as in GNM, then resize (area filter)."""
    rows, cols = image.shape[:2]
    if cols * height > rows * width:
        keep = round(rows * width / height)
        image = image[:, (cols - keep) // 2 : (cols - keep) // 2 + keep]
    else:
        keep = round(cols * height / width)
        image = image[(rows - keep) // 2 : (rows - keep) // 2 + keep]
    return np.ascontiguousarray(cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA))
