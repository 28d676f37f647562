"""The samples to annotate, read from a dataset in the contract: history, goal and ground-truth future.

Trajectories come straight from the parquet columns (no video decoding), so a geometric run over a
large dataset is fast; camera frames are decoded only for the backends that look at them.
"""

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import torch

from ..dataset_contract import (
    ACTION_KEY,
    NAVIGATION_METADATA,
    STATE_KEY,
    NavigationMetadataError,
    read_navigation_metadata,
)
from ..geometry import compose_actions, split_state

_COLUMNS = ("index", "episode_index", "frame_index", STATE_KEY, ACTION_KEY)


@dataclass(frozen=True)
class NavigationSample:
    """One frame t; every position in metres in the robot frame at t (x forward, y left)."""

    # Global frame index (the dataset's `index` column), which keys rationales and the cache.
    index: int
    episode_index: int
    frame_index: int
    # (L, 2) past waypoints t-L..t-1, oldest first.
    history: np.ndarray
    # (2,) goal.
    goal: np.ndarray
    # (K, 2) ground-truth waypoints t+1..t+K; shorter (or empty) near the end of the episode.
    future: np.ndarray
    # Seconds between consecutive waypoints.
    spacing_s: float


def dataset_fps(root: Path) -> float:
    return float(json.loads((root / "meta" / "info.json").read_text())["fps"])


def _read_columns(root: Path) -> dict[str, np.ndarray]:
    tables = [
        pq.read_table(path, columns=list(_COLUMNS)) for path in sorted((root / "data").rglob("*.parquet"))
    ]
    if not tables:
        raise FileNotFoundError(f"{root} holds no data/**/*.parquet: is it a LeRobotDataset root?")
    table = pa.concat_tables(tables)
    order = np.argsort(table.column("index").to_numpy())
    columns = {}
    for name in _COLUMNS:
        # Converted and aggregated datasets store vectors as fixed-size or variable-size lists.
        values = table.column(name).combine_chunks().to_numpy(zero_copy_only=False)
        columns[name] = (np.stack(values) if values.dtype == object else values)[order]
    return columns


def episode_futures(actions: np.ndarray, horizon: int) -> list[np.ndarray]:
    """Per frame of one episode, its next `horizon` waypoints (fewer near the end) in its own frame.

    The episode's actions are composed once into poses in the first frame (every action is a real
    motion, the last one ending at the recording's final pose), then each frame's future is those
    poses seen from its own pose.
    """
    if len(actions) == 0:
        return []
    poses = compose_actions(torch.as_tensor(actions, dtype=torch.float64)).numpy()
    poses = np.concatenate([np.zeros((1, 3)), poses])
    futures = []
    for t, (x, y, yaw) in enumerate(poses[:-1]):
        ahead = poses[t + 1 : t + 1 + horizon, :2] - (x, y)
        cos, sin = np.cos(yaw), np.sin(yaw)
        futures.append(
            np.stack([cos * ahead[:, 0] + sin * ahead[:, 1], -sin * ahead[:, 0] + cos * ahead[:, 1]], 1)
        )
    return futures


def read_samples(
    root: str | Path, horizon_s: float, episodes: Sequence[int] | None = None
) -> list[NavigationSample]:
    """Every frame of the selected episodes (all by default), in `index` order."""
    root = Path(root)
    navigation = read_navigation_metadata(root) or {}
    spacing = float(navigation.get("waypoint_spacing_s") or 1.0 / dataset_fps(root))
    columns = _read_columns(root)
    state = torch.as_tensor(columns[STATE_KEY], dtype=torch.float64)
    history_length = int(navigation.get("history_length") or (state.shape[1] - 2) // 2)
    if 2 * history_length + 2 != state.shape[1]:
        raise NavigationMetadataError(
            f"{root}: {NAVIGATION_METADATA} says history_length={history_length}, but '{STATE_KEY}' holds "
            f"{state.shape[1]} values (2L+2); the dataset contradicts itself."
        )
    history, goal = (part.numpy() for part in split_state(state, history_length))
    horizon = max(1, int(round(horizon_s / spacing)))
    wanted = None if episodes is None else set(episodes)
    samples = []
    for episode in np.unique(columns["episode_index"]):
        if wanted is not None and int(episode) not in wanted:
            continue
        rows = np.flatnonzero(columns["episode_index"] == episode)
        rows = rows[np.argsort(columns["frame_index"][rows])]
        for row, future in zip(rows, episode_futures(columns[ACTION_KEY][rows], horizon), strict=True):
            samples.append(
                NavigationSample(
                    index=int(columns["index"][row]),
                    episode_index=int(episode),
                    frame_index=int(columns["frame_index"][row]),
                    history=history[row],
                    goal=goal[row],
                    future=future,
                    spacing_s=spacing,
                )
            )
    return sorted(samples, key=lambda s: s.index)


class FrameReader:
    """Camera frames of a sample (oldest first, ending at t) through LeRobot's own decoding.

    Used from one thread only: video decoders are not shared across threads.
    """

    def __init__(
        self, root: Path, repo_id: str, image_key: str, offsets: Sequence[int], video_backend: str | None
    ) -> None:
        from lerobot.datasets import LeRobotDataset

        fps = dataset_fps(root)
        self.image_key = image_key
        self.dataset = LeRobotDataset(
            repo_id,
            root=root,
            delta_timestamps={image_key: [offset / fps for offset in offsets]},
            video_backend=video_backend,
        )

    def frames(self, index: int) -> list[np.ndarray]:
        """(H, W, 3) uint8 RGB frames; frames before the episode start are left out, not repeated."""
        item = self.dataset[index]
        clip = item[self.image_key]
        pad = item.get(f"{self.image_key}_is_pad", torch.zeros(len(clip), dtype=torch.bool))
        clip = clip[~pad.bool()]
        return [frame.permute(1, 2, 0).mul(255).round().clamp(0, 255).byte().numpy() for frame in clip]
