"""Pushing the converted splits to the Hub with LeRobot's own dataset push, each with its AutoTraces card.

The local split keeps each episode's recording path as the conversion saw it (the privileged ceiling
simulates those files again); the pushed copy names each file relative to the raw folder instead, so no
path of this machine (a home folder, a user name) is published.
"""

import json
import logging
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

from lerobot.datasets import LeRobotDataset

from lerobot_autotraces.dataset_contract import (
    EPISODE_SOURCES,
    read_episode_sources,
    read_navigation_metadata,
)

from .dataset_card import card_fields

logger = logging.getLogger(__name__)


def _link_or_copy(source: str, target: str) -> None:
    try:
        os.link(source, target)  # the videos and parquet files are not copied where a link can be made
    except OSError:
        shutil.copy2(source, target)


def _path_for_hub(path: str | None, raw_dir: Path) -> str | None:
    """The recording's file relative to the raw folder; its name alone where it lies elsewhere."""
    if path is None:
        return None
    file, raw = Path(path).resolve(), raw_dir.resolve()
    return file.relative_to(raw).as_posix() if file.is_relative_to(raw) else file.name


def stage_for_hub(root: Path, stage: Path, raw_dir: Path) -> Path:
    """A copy of split `root` at `stage` whose episode sources hold no local path (the files are links)."""
    shutil.copytree(root, stage, copy_function=_link_or_copy)
    episodes = read_episode_sources(stage)
    if episodes is not None:
        sources = stage / EPISODE_SOURCES
        sources.unlink()  # a link to the local file: unlinked first, so the local one stays as it is
        lines = [json.dumps({**e, "path": _path_for_hub(e.get("path"), raw_dir)}) for e in episodes]
        sources.write_text("\n".join(lines) + "\n")
    return stage


def push_splits(output_dir: Path, report: dict[str, Any], raw_dir: Path, private: bool = False) -> list[str]:
    """Push every written split (`<repo_id>_<split>`) as a dataset repository; returns their ids."""
    pushed = []
    for split, entry in report["splits"].items():
        if not entry["written"]:
            continue
        root = Path(output_dir) / split
        counts = {key: entry[key] for key in ("recordings", "episodes", "frames")}
        logger.info("Pushing %s (%d episodes) to the Hub as %s", root, counts["episodes"], entry["repo_id"])
        with tempfile.TemporaryDirectory(prefix=f".{split}.hub-", dir=output_dir) as tmp:
            stage = stage_for_hub(root, Path(tmp) / split, raw_dir)
            dataset = LeRobotDataset(entry["repo_id"], root=stage)
            dataset.push_to_hub(private=private, **card_fields(read_navigation_metadata(stage), counts))
        pushed.append(entry["repo_id"])
    return pushed
