"""What every executor shares: which recordings become shards, and how converted shards become the
splits and the report (`plan`, then `assemble`). The executors only differ in where shards are written."""

from __future__ import annotations

import logging
import multiprocessing
import time
from collections.abc import Iterator
from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from . import output
from .errors import ConversionError
from .merge import finish_split
from .recording import Recording
from .report import build_report, write_report
from .shard import init_worker
from .sources import discover
from .splits import SPLITS, assign_splits, read_split_file

if TYPE_CHECKING:
    from .config import ConvertConfig

logger = logging.getLogger(__name__)

# Options that say where and how fast a run went, not what the data are (left out of navigation.json).
MACHINE_SETTINGS = (
    "raw_dir",
    "output_dir",
    "workers",
    "overwrite",
    "push_to_hub",
    "private",
    "executor",
    "tasks",
    "work_dir",
    "slurm",
)


@dataclass
class ShardPlan:
    """The recordings found, the split file's split of each (None without one) and the ones converted."""

    recordings: list[Recording]
    listed: list[str | None] | None
    # Indices into `recordings` of the recordings to convert, each into its own shard, in order.
    shard_ids: list[int]


def plan(cfg: ConvertConfig, recordings: list[Recording] | None = None) -> ShardPlan:
    """Find the recordings (unless given) and leave out those a split file does not list."""
    if recordings is None:
        recordings = discover(cfg.source, cfg.raw_dir, cfg.native_rate)
    if not recordings:
        raise ConversionError(f"no {cfg.source} recordings found under {cfg.raw_dir}")
    split_file = None if cfg.split_file is None else read_split_file(cfg.split_file)
    segment_names = cfg.source in ("scand", "recon")  # GNM names their segments <file>_<k>
    listed = assign_splits(recordings, 0.0, cfg.seed, split_file, segment_names) if split_file else None
    shard_ids = [i for i in range(len(recordings)) if listed is None or listed[i]]
    return ShardPlan(recordings, listed, shard_ids)


@contextmanager
def worker_pool(workers: int) -> Iterator[ProcessPoolExecutor | None]:
    """Spawned worker processes (None: work in this process); pending work is cancelled on errors."""
    if workers == 1:
        yield None
        return
    context = multiprocessing.get_context("spawn")
    counter = context.Value("i", 0)
    pool = ProcessPoolExecutor(workers, context, initializer=init_worker, initargs=(counter,))
    try:
        yield pool
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def fault(entry: dict[str, Any]) -> str | None:
    """The one-line reason `--on_error=fail` stops for, if this file has one."""
    if entry["status"] == "failed":
        reason = entry["reason"]
    elif entry.get("faults"):
        more = len(entry["faults"]) - 1
        reason = entry["faults"][0] + (f" (and {more} more)" if more else "")
    else:
        return None
    named = (entry["path"] and entry["path"] in reason) or reason.startswith(f"{entry['name']}: ")
    return reason if named else f"{entry['name']}: {reason}"


def _unlisted(recording: Recording, split_file: Path | None) -> dict[str, Any]:
    path = getattr(recording, "path", None)
    reason = f"listed in neither split of {split_file}"
    return {
        "name": recording.name,
        "path": None if path is None else str(path),
        "status": "unlisted",
        "reason": reason,
    }


def _navigation(cfg: ConvertConfig, split: str) -> dict[str, Any]:
    """meta/navigation.json of a split (the robot is added from the converted recordings)."""
    return {
        "history_length": cfg.history,
        "fps": int(cfg.fps),
        "goal_horizon_s": cfg.goal_horizon_s,
        "goal_horizon_steps": cfg.goal_steps,
        "source": cfg.source,
        "image_size": cfg.image_size,
        "split": split,
        "conversion": {k: v for k, v in cfg.settings().items() if k not in MACHINE_SETTINGS},
    }


def _split(cfg: ConvertConfig, shard_plan: ShardPlan, results: dict[int, dict[str, Any]]) -> dict[int, str]:
    """The split of each converted recording, drawn among the converted ones (so that the fractions count
    usable recordings and a broken file cannot empty a split): test and val, or, with a split file, its
    test and val from the converted recordings it puts in train."""
    recordings = shard_plan.recordings
    converted = [i for i, entry in results.items() if entry["status"] == "converted"]
    if shard_plan.listed is None:
        drawn = assign_splits(
            [recordings[i] for i in converted], cfg.test_fraction, cfg.seed, val_fraction=cfg.val_fraction
        )
        return dict(zip(converted, drawn, strict=True))
    splits = {i: str(shard_plan.listed[i]) for i in converted}
    train = [i for i in converted if splits[i] == "train"]
    drawn = assign_splits([recordings[i] for i in train], 0.0, cfg.seed, val_fraction=cfg.val_fraction)
    return splits | dict(zip(train, drawn, strict=True))


def _empty_reason(cfg: ConvertConfig, split: str, splits: dict[int, str]) -> str:
    """Why a split got no converted recording, for the log."""
    counts = ", ".join(f"{sum(s == name for s in splits.values())} {name}" for name in SPLITS)
    if cfg.split_file is not None and split != "val":
        return f"converted recordings: {counts}; {cfg.split_file} puts none of them in {split}"
    if split == "train":
        return f"converted recordings: {counts}"
    fraction = cfg.val_fraction if split == "val" else cfg.test_fraction
    if not fraction:
        return f"converted recordings: {counts}; --{split}_fraction=0"
    pool = "of the split file's train recordings" if cfg.split_file is not None else "recordings"
    option = f"--{split}_fraction={fraction:g}"
    return f"converted recordings: {counts}; too few {pool} for {option} (train keeps one)"


def _write_splits(
    cfg: ConvertConfig,
    partial: Path,
    files: list[dict[str, Any]],
    shards: dict[int, Path],
    splits: dict[int, str],
    pool: Executor | None,
    keep_shards: bool,
) -> dict[str, dict[str, Any]]:
    """Merge each split's shards into partial/<split>; a split with no converted recording is not written."""
    written = {}
    for split in SPLITS:
        members = [(files[i], root) for i, root in shards.items() if splits.get(i) == split]
        if not any(entry["status"] == "converted" for entry, _ in members):
            if splits:
                reason = _empty_reason(cfg, split, splits)
                logger.warning(
                    "The %s split is empty: %s is not written (%s)", split, cfg.output_dir / split, reason
                )
            continue
        repo_id = f"{cfg.dataset_repo_id}_{split}"
        navigation = _navigation(cfg, split)
        written[split] = finish_split(partial / split, repo_id, members, navigation, pool, keep_shards)
    return written


def assemble(
    cfg: ConvertConfig,
    shard_plan: ShardPlan,
    results: dict[int, dict[str, Any]],
    shards: dict[int, Path],
    partial: Path,
    pool: Executor | None,
    start: float,
    keep_shards: bool = False,
) -> dict[str, Any]:
    """Draw the splits, merge the converted shards into partial/<split> and write the report there.

    `results` and `shards` are keyed by recording index (`shard_plan.shard_ids`); `start` is the run's
    perf_counter start, for the report's wall time. Shards are deleted as they are merged unless kept.
    """
    splits = _split(cfg, shard_plan, results)
    files = [
        {**results[i], "split": splits.get(i)} if i in results else _unlisted(recording, cfg.split_file)
        for i, recording in enumerate(shard_plan.recordings)
    ]
    merge_start = time.perf_counter()
    written = _write_splits(cfg, partial, files, shards, splits, pool, keep_shards)
    if not written:
        reasons = "; ".join(f"{f['name']}: {f['reason']}" for f in files[:3])
        raise ConversionError(f"no recording converted ({len(files)} found): {reasons}")
    wall = time.perf_counter() - start
    report = build_report(cfg.settings(), files, written, time.perf_counter() - merge_start, wall)
    write_report(partial / output.REPORT_FILE, report)
    return report
