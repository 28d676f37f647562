"""Checks of written datasets against the contract's episode ends: every `action` is a real motion.

An episode of K poses is K-1 frames; its final pose is not a frame, so the last frame's next pose comes
from outside the dataset (the raw recording, or the generator's own poses).
"""

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from lerobot.datasets import LeRobotDataset

from conversion.merge import EPISODE_SOURCES
from conversion.recording import Recording
from lerobot_autotraces.dataset_contract import to_frame
from lerobot_autotraces.geometry import compose_actions


def episodes(root: Path | str) -> dict[int, dict[str, np.ndarray]]:
    """Per episode, its rows of state, action and pose, in frame order."""
    keys = ["observation.state", "action", "pose", "episode_index", "frame_index"]
    data = LeRobotDataset("local/check", root=root).hf_dataset.select_columns(keys).with_format("numpy")[:]
    out = {}
    for episode in np.unique(data["episode_index"]):
        rows = np.flatnonzero(data["episode_index"] == episode)
        rows = rows[np.argsort(data["frame_index"][rows])]
        out[int(episode)] = {key: np.asarray(data[key][rows], dtype=np.float64) for key in keys[:3]}
    return out


def episode_sources(root: Path | str) -> list[dict]:
    """The converters' meta/episode_sources.jsonl, one dict per episode in episode order."""
    return [json.loads(line) for line in (Path(root) / EPISODE_SOURCES).read_text().splitlines()]


def _angle(a: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * a))


def assert_actions_reach_next_poses(
    root: Path | str, final_pose_of: Callable[[int], np.ndarray], atol: float = 1e-4
) -> int:
    """Composing action t from pose t gives pose t+1 for every frame, and each episode's last frame reaches
    `final_pose_of(episode)` (its dropped final pose, (x, y, yaw) from the raw data); the last frame's
    goal is that pose too. Returns the number of frames checked."""
    checked = 0
    for episode, data in episodes(root).items():
        poses, actions, states = data["pose"], data["action"], data["observation.state"]
        final = np.asarray(final_pose_of(episode), dtype=np.float64)
        following = np.concatenate([poses[1:], final[None]])
        cos, sin = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        stepped = np.stack(
            [
                poses[:, 0] + cos * actions[:, 0] - sin * actions[:, 1],
                poses[:, 1] + sin * actions[:, 0] + cos * actions[:, 1],
                poses[:, 2] + actions[:, 2],
            ],
            axis=-1,
        )
        np.testing.assert_allclose(stepped[:, :2], following[:, :2], atol=atol, err_msg=f"episode {episode}")
        assert np.abs(_angle(stepped[:, 2] - following[:, 2])).max() < atol, f"episode {episode} yaw"
        # The whole episode: its composed actions, seen from its first pose, visit every later pose.
        chain = compose_actions(torch.from_numpy(actions))[:, :2].numpy()
        np.testing.assert_allclose(chain, to_frame(following[:, :2], poses[0]), atol=10 * atol)
        np.testing.assert_allclose(states[-1, -2:], actions[-1, :2], atol=atol)  # the goal: the final pose
        assert (np.linalg.norm(actions[:, :2], axis=1) > 0).all(), f"episode {episode}: a zero action"
        checked += len(actions)
    return checked


def interpolate_pose(times: np.ndarray, poses: np.ndarray, at: float) -> np.ndarray:
    """The raw odometry (x, y, yaw) at time `at`, linear (yaw along the shorter arc)."""
    order = np.argsort(times)
    times, poses = times[order], poses[order]
    yaw = np.unwrap(poses[:, 2])
    return np.array(
        [np.interp(at, times, poses[:, 0]), np.interp(at, times, poses[:, 1]), np.interp(at, times, yaw)]
    )


def final_poses(root: Path | str, pose_at: Callable[[str, float], np.ndarray]) -> Callable[[int], np.ndarray]:
    """Each converted episode's dropped final pose: `pose_at(recording, end_s)` from its raw data."""
    ends = {e["episode_index"]: (e["recording"], e["end_s"]) for e in episode_sources(root)}
    return lambda episode: pose_at(*ends[episode])


def raw_odometry(recordings: dict[str, Recording]) -> Callable[[str, float], np.ndarray]:
    """`pose_at` for `final_poses` from the readers' own odometry streams (read once each)."""
    streams = {name: recording.read_streams() for name, recording in recordings.items()}
    return lambda name, at: interpolate_pose(streams[name].pose_times, streams[name].poses, at)
