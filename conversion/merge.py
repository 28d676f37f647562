"""A split's dataset: its shards merged with LeRobot's `aggregate_datasets`, then the navigation metadata,
the episode provenance and the dataset card.

LeRobot appends each source to a growing destination file (re-muxing videos, rewriting parquet), so one
call over thousands of shards slows down as files grow. Shards are therefore merged FAN_IN at a time, in
a tree whose levels run in parallel on the worker pool; episode order is kept.
"""

import json
import shutil
from concurrent.futures import Executor
from pathlib import Path
from typing import Any

from lerobot.datasets.aggregate import aggregate_datasets
from lerobot.datasets.io_utils import load_info, write_info

from lerobot_autotraces.dataset_contract import (
    EPISODE_SOURCES,
    IMAGE_KEY,
    NAVIGATION_METADATA,
    STATE_KEY,
    write_navigation_metadata,
)

from .dataset_card import write_dataset_card
from .errors import ConversionError

# Datasets merged per aggregate_datasets call.
FAN_IN = 32


def aggregate_and_remove(sources: list[Path], root: Path, repo_id: str, remove: bool = True) -> Path:
    """Merge `sources` into `root` in order, then delete them (this run's temporary datasets) if `remove`."""
    aggregate_datasets([f"part/{s.name}" for s in sources], repo_id, roots=sources, aggr_root=root)
    for source in sources if remove else ():
        shutil.rmtree(source)
    return root


def merge_shards(
    shards: list[Path], root: Path, repo_id: str, pool: Executor | None, keep_shards: bool = False
) -> None:
    """Merge in a tree of FAN_IN; intermediate merges are always deleted, the shards unless kept."""
    level, depth = list(shards), 0
    while len(level) > FAN_IN:
        groups = [level[i : i + FAN_IN] for i in range(0, len(level), FAN_IN)]
        targets = [root.parent / f"{root.name}.merge{depth}-{j:05d}" for j in range(len(groups))]
        ids = [f"part/{target.name}" for target in targets]
        remove = [depth > 0 or not keep_shards] * len(groups)
        level = list((pool.map if pool else map)(aggregate_and_remove, groups, targets, ids, remove))
        depth += 1
    aggregate_and_remove(level, root, repo_id, remove=depth > 0 or not keep_shards)


def check_navigation_matches(root: Path, features: dict[str, Any], navigation: dict[str, Any]) -> None:
    """Refuse to publish a split whose navigation.json would contradict its own features: the state's
    width must be 2L+2 for its history_length, the image its WIDTHxHEIGHT (shards made with other
    settings than the run's would otherwise be merged under the run's navigation.json)."""
    differ = []
    state = list(features.get(STATE_KEY, {}).get("shape") or [])
    history = navigation["history_length"]
    if state != [2 * history + 2]:
        differ.append(
            f"'{STATE_KEY}' has shape {state}, not [{2 * history + 2}] for history_length={history}"
        )
    width, _, height = str(navigation.get("image_size", "")).lower().partition("x")
    image = list(features.get(IMAGE_KEY, {}).get("shape") or [])
    if width.isdigit() and height.isdigit() and image[:2] != [int(height), int(width)]:
        differ.append(f"'{IMAGE_KEY}' has shape {image}, not {navigation['image_size']} (WIDTHxHEIGHT)")
    if differ:
        raise ConversionError(
            f"{root.name}: the merged shards contradict the {NAVIGATION_METADATA} this run would write: "
            + "; ".join(differ)
            + " (shards made with other settings); nothing is published"
        )


def finish_split(
    root: Path,
    repo_id: str,
    entries: list[tuple[dict[str, Any], Path]],
    navigation: dict[str, Any],
    pool: Executor | None,
    keep_shards: bool = False,
) -> dict[str, Any]:
    """Write the split dataset at `root` from the (report entry, shard) pairs of its recordings."""
    converted = [(entry, shard) for entry, shard in entries if entry["status"] == "converted"]
    merge_shards([shard for _, shard in converted], root, repo_id, pool, keep_shards)
    robot = ",".join(sorted({entry["robot"] for entry, _ in converted}))
    check_navigation_matches(root, load_info(root).features, navigation)
    sources = [
        {"recording": entry["name"], "path": entry["path"], "robot": entry["robot"], **segment}
        for entry, _ in converted
        for segment in entry["segments"]
    ]
    counts = publish_merged(root, repo_id, sources, {**navigation, "robot": robot}, len(converted))
    return {"written": True, "repo_id": repo_id, "robot": robot, **counts}


def publish_merged(
    root: Path, repo_id: str, sources: list[dict[str, Any]], navigation: dict[str, Any], recordings: int
) -> dict[str, Any]:
    """Write what `aggregate_datasets` does not carry into the merged dataset at `root`: the robots in
    info.json (the merged parts carry none: LeRobot merges only equal robot types), each episode's source
    renumbered in order, the navigation metadata and the card. Returns the card's counts."""
    info = load_info(root)
    info.robot_type = navigation["robot"]
    write_info(info, root)
    lines = [
        json.dumps({"episode_index": i, **{k: v for k, v in source.items() if k != "episode_index"}})
        for i, source in enumerate(sources)
    ]
    (root / EPISODE_SOURCES).write_text("\n".join(lines) + "\n")
    write_navigation_metadata(root, **navigation)
    counts = {"recordings": recordings, "episodes": info.total_episodes, "frames": info.total_frames}
    write_dataset_card(root, repo_id, navigation, counts)
    return counts
