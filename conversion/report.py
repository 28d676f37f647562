"""OUT/conversion_report.json: every file with its fate, what was left out and why, counts and timings."""

import json
from pathlib import Path
from typing import Any

from lerobot_autotraces.utils.jsonl_log import write_atomic

from .splits import SPLITS

STAGES = ("decoding", "resampling", "encoding")


def skipped_entries(files: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The files that gave no episode, each with its reason."""
    return [
        {"name": f["name"], "path": f["path"], "reason": f["reason"]}
        for f in files
        if f["status"] != "converted"
    ]


def build_report(
    settings: dict[str, Any],
    files: list[dict[str, Any]],
    splits: dict[str, dict[str, Any]],
    aggregating_s: float,
    wall_s: float,
) -> dict[str, Any]:
    """Stage seconds are summed over files (over workers, so they can exceed the wall time)."""
    frames = sum(split["frames"] for split in splits.values())
    seconds = {stage: sum(f.get("seconds", {}).get(stage, 0.0) for f in files) for stage in STAGES}
    return {
        "settings": settings,
        "files_found": len(files),
        "files_converted": sum(f["status"] == "converted" for f in files),
        "skipped": skipped_entries(files),
        "splits": {
            split: splits.get(split, {"written": False, "recordings": 0, "episodes": 0, "frames": 0})
            for split in SPLITS
        },
        "frames": frames,
        "seconds": {**seconds, "aggregating": aggregating_s, "wall": wall_s},
        "frames_per_second": frames / wall_s if wall_s > 0 else 0.0,
        "files": files,
    }


def write_report(path: Path, report: dict[str, Any]) -> None:
    """The report is what marks a conversion complete: written whole or not at all."""
    write_atomic(path, json.dumps(report, indent=2))
