"""`autotraces-convert`: raw navigation recordings -> OUT/train, OUT/val and OUT/test LeRobotDatasets.

    autotraces-convert --source=scand --raw_dir=raw/scand --output_dir=data/scand --workers=8

Each recording converts in its own worker into a shard dataset; the shards of each split are then
merged with LeRobot's `aggregate_datasets`. The Python API is `convert(cfg)`, which returns the report.
"""

import logging
import math
import multiprocessing
import shutil
import sys
import time
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import draccus
from lerobot.utils.utils import init_logging
from tqdm import tqdm

from . import output
from .errors import ConversionError
from .hub_push import push_splits
from .merge import finish_split
from .recording import Recording
from .report import build_report, write_report
from .resample import SamplingSettings
from .shard import ShardSettings, convert_recording, init_worker
from .sources import DEFAULT_NATIVE_FPS, SOURCES, discover
from .splits import SPLITS, assign_splits, read_split_file

logger = logging.getLogger(__name__)

ON_ERROR = ("skip", "fail")
# Options that say where and how fast a run went, not what the data are (left out of navigation.json).
_MACHINE_SETTINGS = ("raw_dir", "output_dir", "workers", "overwrite", "push_to_hub", "private")


@dataclass
class ConvertConfig:
    # Raw dataset family: scand (ROS1 bags), recon (HDF5 files), gostanford or gnm (GNM processed folders).
    source: str
    # Folder of raw recordings, searched recursively (or a single bag / HDF5 file / trajectory folder).
    raw_dir: Path
    # Output folder: OUT/train, OUT/val, OUT/test (LeRobotDatasets) and OUT/conversion_report.json.
    output_dir: Path
    # Output frames per second, one waypoint per frame (LeRobot stores fps as a whole number).
    fps: float = 1.0
    # Past waypoints L in observation.state.
    history: int = 8
    # Goal: the position this many seconds ahead, clamped to the episode end (a destination, not a target).
    goal_horizon_s: float = 30.0
    # Output image WIDTHxHEIGHT; frames are centre-cropped to its aspect (4:3 for the default) first.
    image_size: str = "160x120"
    # Share of recordings (split groups) in the test split when no split file is given.
    test_fraction: float = 0.1
    # Share of recordings (split groups) in the validation split; with --split_file, of its train groups.
    val_fraction: float = 0.1
    # GNM traj_names.txt listing the test recordings, or a GNM split folder with {train,test}/traj_names.txt.
    split_file: Path | None = None
    # Seed of the random train/val/test split.
    seed: int = 0
    # Worker processes, each converting one recording at a time into its own shard.
    workers: int = 1
    # skip: leave a bad file or span out and name it in the report; fail: stop at the first (exit status 1).
    on_error: str = "skip"
    # Store frames as MP4 video (true) or as PNG images (false).
    use_videos: bool = True
    # Dataset id; the splits are <repo_id>_train, <repo_id>_val and <repo_id>_test (default: local/<source>).
    repo_id: str | None = None
    # Frame rate of GNM folders and RECON files, which store no clock: 4 Hz as GNM (RECON's is unconfirmed).
    native_fps: float | None = None
    # Largest gap between a sample time and its image, and between that image and odometry (seconds).
    pair_tolerance_s: float = 0.1
    # Odometry faster than this is a jump and splits the segment (metres per second).
    max_speed_mps: float = 5.0
    # Segments that would write fewer frames are dropped (K poses write K-1 frames; the last ends a motion).
    min_segment_frames: int = 10
    # Replace a complete conversion already in output_dir.
    overwrite: bool = False
    # Task text stored with every frame (LeRobot requires one).
    task: str = "Navigate to the goal."
    # Push each written split to the Hub as dataset <repo_id>_<split> (needs --repo_id=<user>/<name>).
    push_to_hub: bool = False
    # Create the pushed repositories as private.
    private: bool = False

    def __post_init__(self) -> None:
        self.raw_dir, self.output_dir = Path(self.raw_dir), Path(self.output_dir)
        self.split_file = None if self.split_file is None else Path(self.split_file)
        if self.source not in SOURCES:
            raise ConversionError(f"--source must be one of {', '.join(SOURCES)}, not {self.source!r}")
        if self.push_to_hub and (self.repo_id is None or self.repo_id.startswith("local/")):
            raise ConversionError(
                "--push_to_hub=true needs --repo_id=<user>/<name> (the splits are pushed as it)"
            )
        if self.on_error not in ON_ERROR:
            raise ConversionError(f"--on_error must be skip or fail, not {self.on_error!r}")
        if not (self.fps > 0 and float(self.fps).is_integer()):
            raise ConversionError(f"--fps must be a positive whole number (LeRobot's fps), not {self.fps}")
        if self.native_fps is not None and not (math.isfinite(self.native_fps) and self.native_fps > 0):
            raise ConversionError(f"--native_fps must be positive, not {self.native_fps}")
        width, _, height = self.image_size.lower().partition("x")
        if not (width.isdigit() and height.isdigit() and int(width) > 0 and int(height) > 0):
            raise ConversionError(f"--image_size must be WIDTHxHEIGHT, e.g. 160x120, not {self.image_size!r}")
        checks = {
            "--history must be >= 0": self.history >= 0,
            "--goal_horizon_s must be >= 0": self.goal_horizon_s >= 0,
            "--test_fraction must be in [0, 1)": 0 <= self.test_fraction < 1,
            "--val_fraction must be in [0, 1)": 0 <= self.val_fraction < 1,
            "--test_fraction + --val_fraction must be < 1": self.test_fraction + self.val_fraction < 1,
            "--workers must be >= 1": self.workers >= 1,
            "--pair_tolerance_s must be >= 0": self.pair_tolerance_s >= 0,
            "--max_speed_mps must be > 0": self.max_speed_mps > 0,
            "--min_segment_frames must be >= 1": self.min_segment_frames >= 1,
        }
        for message, ok in checks.items():
            if not ok:
                raise ConversionError(message)

    @property
    def width_height(self) -> tuple[int, int]:
        width, _, height = self.image_size.lower().partition("x")
        return int(width), int(height)

    @property
    def dataset_repo_id(self) -> str:
        return self.repo_id or f"local/{self.source}"

    @property
    def goal_steps(self) -> int:
        """Frames between t and its goal (before the clamp to the episode end)."""
        return round(self.goal_horizon_s * int(self.fps))

    @property
    def native_rate(self) -> float:
        return DEFAULT_NATIVE_FPS if self.native_fps is None else self.native_fps

    def shard_settings(self) -> ShardSettings:
        fps = int(self.fps)
        return ShardSettings(
            sampling=SamplingSettings(fps, self.pair_tolerance_s, self.max_speed_mps),
            history_length=self.history,
            goal_steps=self.goal_steps,
            image_size=self.width_height,
            use_videos=self.use_videos,
            min_segment_frames=self.min_segment_frames,
            task=self.task,
        )

    def settings(self) -> dict[str, Any]:
        """The options that shaped the data, as stored in the report and navigation.json."""
        settings = {key: str(v) if isinstance(v, Path) else v for key, v in asdict(self).items()}
        if self.source in ("recon", "gnm", "gostanford"):
            settings["native_fps"] = self.native_rate
        return settings


def _fault(entry: dict[str, Any]) -> str | None:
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


@contextmanager
def _worker_pool(workers: int) -> Iterator[ProcessPoolExecutor | None]:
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


def _run_shards(
    pool: ProcessPoolExecutor | None, jobs: list[tuple[Recording, Path]], settings: ShardSettings, fail: bool
) -> list[dict[str, Any]]:
    """Convert every recording into its shard; results in job order. Stops early under --on_error=fail."""
    results: list[dict[str, Any]] = [{}] * len(jobs)
    with tqdm(total=len(jobs), desc="recordings", unit="file", position=0) as overall:

        def collect(i: int, entry: dict[str, Any]) -> None:
            results[i] = entry
            overall.update()
            if fail and (reason := _fault(entry)):
                raise ConversionError(reason)

        if pool is None:
            for i, (recording, root) in enumerate(jobs):
                collect(i, convert_recording(recording, root, settings))
        else:
            pending = {
                pool.submit(convert_recording, rec, root, settings): i for i, (rec, root) in enumerate(jobs)
            }
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    collect(pending.pop(future), future.result())
    return results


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
        "conversion": {k: v for k, v in cfg.settings().items() if k not in _MACHINE_SETTINGS},
    }


def _split(
    cfg: ConvertConfig,
    recordings: list[Recording],
    results: dict[int, dict[str, Any]],
    listed: list[str | None] | None,
) -> dict[int, str]:
    """The split of each converted recording, drawn among the converted ones (so that the fractions count
    usable recordings and a broken file cannot empty a split): test and val, or, with a split file, its
    test and val from the converted recordings it puts in train."""
    converted = [i for i, entry in results.items() if entry["status"] == "converted"]
    if listed is None:
        drawn = assign_splits(
            [recordings[i] for i in converted], cfg.test_fraction, cfg.seed, val_fraction=cfg.val_fraction
        )
        return dict(zip(converted, drawn, strict=True))
    splits = {i: str(listed[i]) for i in converted}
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
    pool: ProcessPoolExecutor | None,
) -> dict[str, dict[str, Any]]:
    """Merge each split's shards into partial/<split>; a split with no converted recording is not written."""
    written = {}
    for split in SPLITS:
        members = [(files[i], root) for i, root in shards.items() if splits.get(i) == split]
        if not any(entry["status"] == "converted" for entry, _ in members):
            if splits:
                reason = _empty_reason(cfg, split, splits)
                logger.warning("The %s split is empty: OUT/%s is not written (%s)", split, split, reason)
            continue
        repo_id = f"{cfg.dataset_repo_id}_{split}"
        written[split] = finish_split(partial / split, repo_id, members, _navigation(cfg, split), pool)
    return written


def convert(cfg: ConvertConfig, recordings: list[Recording] | None = None) -> dict[str, Any]:
    """Convert `cfg.raw_dir` (or the given readers) into OUT/train, OUT/val and OUT/test; returns the report.

    Raises ConversionError for unusable options or input, and for the first fault under --on_error=fail;
    OUT is then left as it was.
    """
    start = time.perf_counter()
    out = cfg.output_dir.resolve()
    partial = output.begin(out, cfg.overwrite)
    try:
        if recordings is None:
            recordings = discover(cfg.source, cfg.raw_dir, cfg.native_rate)
        if not recordings:
            raise ConversionError(f"no {cfg.source} recordings found under {cfg.raw_dir}")
        split_file = None if cfg.split_file is None else read_split_file(cfg.split_file)
        segment_names = cfg.source in ("scand", "recon")  # GNM names their segments <file>_<k>
        listed = assign_splits(recordings, 0.0, cfg.seed, split_file, segment_names) if split_file else None
        shards = {
            i: partial / "shards" / f"{i:05d}" for i in range(len(recordings)) if listed is None or listed[i]
        }
        (partial / "shards").mkdir()
        jobs = [(recordings[i], root) for i, root in shards.items()]
        with _worker_pool(max(1, min(cfg.workers, len(jobs)))) as pool:
            entries = _run_shards(pool, jobs, cfg.shard_settings(), cfg.on_error == "fail")
            results = dict(zip(shards, entries, strict=True))
            splits = _split(cfg, recordings, results, listed)
            files = [
                {**results[i], "split": splits.get(i)}
                if i in results
                else _unlisted(recording, cfg.split_file)
                for i, recording in enumerate(recordings)
            ]
            merge_start = time.perf_counter()
            written = _write_splits(cfg, partial, files, shards, splits, pool)
        if not written:
            reasons = "; ".join(f"{f['name']}: {f['reason']}" for f in files[:3])
            raise ConversionError(f"no recording converted ({len(files)} found): {reasons}")
        wall = time.perf_counter() - start
        report = build_report(cfg.settings(), files, written, time.perf_counter() - merge_start, wall)
        write_report(partial / output.REPORT_FILE, report)
        output.publish(partial, out)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    return report


def main(args: list[str] | None = None) -> None:
    init_logging()
    try:
        cfg = draccus.parse(ConvertConfig, args=args)
        report = convert(cfg)
    except ConversionError as err:
        sys.exit(f"autotraces-convert: {err}")
    for skipped in report["skipped"]:
        logger.warning("Skipped %s: %s", skipped["name"], skipped["reason"])
    for split, counts in report["splits"].items():
        if counts["written"]:
            logger.info("%s: %d episodes, %d frames", split, counts["episodes"], counts["frames"])
    logger.info(
        "%d of %d files converted, %d skipped; %.1f frames/s; report in %s",
        report["files_converted"],
        report["files_found"],
        len(report["skipped"]),
        report["frames_per_second"],
        cfg.output_dir / output.REPORT_FILE,
    )
    if cfg.push_to_hub:
        for repo_id in push_splits(cfg.output_dir, report, cfg.private):
            logger.info("Pushed https://huggingface.co/datasets/%s", repo_id)


if __name__ == "__main__":
    main()
