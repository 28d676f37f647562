"""One segment's poses and images -> the per-frame features of the dataset contract (see README)."""

import cv2
import numpy as np

from lerobot_autotraces.dataset_contract import to_frame


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Angles in [-pi, pi)."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


def robot_frame_states(poses: np.ndarray, history_length: int, goal_steps: int) -> np.ndarray:
    """`observation.state` (K, 2L+2): waypoints t-L..t-1 then the goal t+goal_steps, in the frame at t.

    Indices before the segment start clamp to its first pose and the goal clamps to its last pose,
    so every frame of a segment carries the same layout without padding.
    """
    t = np.arange(len(poses))
    past = np.maximum(t[:, None] + np.arange(-history_length, 0)[None, :], 0)
    goal = np.minimum(t + goal_steps, len(poses) - 1)
    points = np.concatenate([poses[past, :2], poses[goal, None, :2]], axis=1)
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
    poses: np.ndarray, history_length: int, goal_steps: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The K-1 frames of a segment of K poses: (`observation.state`, `action`, `pose`) rows.

    States and goals are computed from all K poses (a goal may be the final pose); the final pose is
    not a frame of its own: it is where the last frame's action ends.
    """
    states = robot_frame_states(poses, history_length, goal_steps)[:-1]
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
