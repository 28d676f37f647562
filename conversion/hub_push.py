"""Pushing the converted splits to the Hub with LeRobot's own dataset push, each with its AutoTraces card."""

import logging
from pathlib import Path
from typing import Any

from lerobot.datasets import LeRobotDataset

from lerobot_autotraces.dataset_contract import read_navigation_metadata

from .dataset_card import card_fields

logger = logging.getLogger(__name__)


def push_splits(output_dir: Path, report: dict[str, Any], private: bool = False) -> list[str]:
    """Push every written split (`<repo_id>_<split>`) as a dataset repository; returns their ids."""
    pushed = []
    for split, entry in report["splits"].items():
        if not entry["written"]:
            continue
        root = Path(output_dir) / split
        counts = {key: entry[key] for key in ("recordings", "episodes", "frames")}
        dataset = LeRobotDataset(entry["repo_id"], root=root)
        logger.info("Pushing %s (%d episodes) to the Hub as %s", root, counts["episodes"], entry["repo_id"])
        dataset.push_to_hub(private=private, **card_fields(read_navigation_metadata(root), counts))
        pushed.append(entry["repo_id"])
    return pushed
