"""`autotraces-convert`'s options: what a conversion reads, writes and how it runs; and
`autotraces-combine`'s: which converted datasets it merges into one.

A leaf module (as `lerobot/configs/`), so the local and datatrove runners both read it without importing
each other.
"""

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from lerobot_autotraces.utils.setting_ranges import Range, check_fields, parse_image_size

from .errors import ConversionError
from .resample import SamplingSettings
from .shard import ShardSettings
from .sources import DEFAULT_NATIVE_FPS, SOURCES

ON_ERROR = ("skip", "fail")
EXECUTORS = ("local", "datatrove", "slurm")


@dataclass
class SlurmOptions:
    """Where and how `--executor=slurm` submits its jobs (datatrove's SlurmPipelineExecutor options)."""

    # Partition the conversion and aggregation jobs run on (required with --executor=slurm).
    partition: str | None = None
    # Time limit of each job, as Slurm reads it (HH:MM:SS).
    time: str = "04:00:00"
    # CPUs per task (a task converts its recordings one at a time; decoding uses a few threads).
    cpus_per_task: int = 2
    # Memory per CPU, in GB.
    mem_per_cpu_gb: int = 4
    # Name of the conversion job (the aggregation job is named <job_name>-aggregate).
    job_name: str = "autotraces-convert"
    # Folder of Slurm's own stdout/stderr files (default: <work_dir>/slurm_logs).
    logs_dir: Path | None = None
    # Shell line run before each task, e.g. "source .venv/bin/activate".
    env_command: str | None = None
    # Quality of service of the jobs.
    qos: str = "normal"


# The range of each option that sizes the conversion's output, memory or time.
CONVERT_RANGES: dict[str, Range] = {
    "fps": Range(0, 100, low_open=True),
    "history": Range(0, 64, whole=True),
    "goal_horizon_s": Range(0, 3600),
    "workers": Range(1, 256, whole=True),
    "tasks": Range(1, 1_000_000, whole=True, optional=True),
    "native_fps": Range(0, 1000, low_open=True, optional=True),
    "pair_tolerance_s": Range(0, 60),
    "max_speed_mps": Range(0, 100, low_open=True),
    "min_segment_frames": Range(1, 1_000_000, whole=True),
    "seed": Range(0, 2**63 - 1, whole=True),
}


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
    # local: this process and --workers worker processes; datatrove: datatrove's LocalPipelineExecutor
    # (--tasks shards, --workers at once, resumable); slurm: datatrove's SlurmPipelineExecutor (--slurm.*).
    executor: str = "local"
    # datatrove / slurm: tasks, each converting one shard (a contiguous run) of the recordings (default: one
    # task per recording).
    tasks: int | None = None
    # datatrove / slurm: resumable work folder (shards, task logs, completions); default OUT.datatrove.
    work_dir: Path | None = None
    # slurm: the cluster options.
    slurm: SlurmOptions = field(default_factory=SlurmOptions)
    # skip: leave a bad file or span out and name it in the report; fail: stop at the first (exit status 2).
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
        if self.executor not in EXECUTORS:
            raise ConversionError(f"--executor must be one of {', '.join(EXECUTORS)}, not {self.executor!r}")
        if self.executor == "slurm" and not self.slurm.partition:
            raise ConversionError("--executor=slurm needs --slurm.partition=<partition>")
        self.work_dir = None if self.work_dir is None else Path(self.work_dir)
        if self.on_error not in ON_ERROR:
            raise ConversionError(f"--on_error must be skip or fail, not {self.on_error!r}")
        check_fields(self, CONVERT_RANGES, prefix="--", error=ConversionError)
        if not float(self.fps).is_integer():
            raise ConversionError(f"--fps must be a positive whole number (LeRobot's fps), not {self.fps}")
        parse_image_size(self.image_size, error=ConversionError)
        checks = {
            "--test_fraction must be in [0, 1)": 0 <= self.test_fraction < 1,
            "--val_fraction must be in [0, 1)": 0 <= self.val_fraction < 1,
            "--test_fraction + --val_fraction must be < 1": self.test_fraction + self.val_fraction < 1,
        }
        for message, ok in checks.items():
            if not ok:
                raise ConversionError(message)

    @property
    def width_height(self) -> tuple[int, int]:
        return parse_image_size(self.image_size, error=ConversionError)

    @property
    def dataset_repo_id(self) -> str:
        return self.repo_id or f"local/{self.source}"

    @property
    def goal_steps(self) -> int:
        """Frames between t and its goal (before the clamp to the episode end)."""
        return round(self.goal_horizon_s * int(self.fps))

    @property
    def datatrove_dir(self) -> Path:
        """The datatrove executors' resumable work folder."""
        out = self.output_dir.resolve()
        return self.work_dir or out.parent / f"{out.name}.datatrove"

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
        settings = json.loads(json.dumps(asdict(self), default=str))  # Paths as strings, at any depth
        if self.source in ("recon", "gnm", "gostanford"):
            settings["native_fps"] = self.native_rate
        return settings


@dataclass
class CombineConfig:
    """`autotraces-combine`'s options."""

    # Converted dataset roots, comma-separated, in order (each with meta/navigation.json and
    # meta/episode_sources.jsonl, as autotraces-convert writes them).
    datasets: str = ""
    # Root of the combined dataset (written whole, or not at all).
    output_dir: Path | None = None
    # Repo id recorded in the combined dataset's card.
    repo_id: str = "local/combined"
    # Replace a dataset already at output_dir.
    overwrite: bool = False

    def __post_init__(self) -> None:
        if len(self.roots) < 2:
            raise ConversionError("--datasets: name at least two converted datasets, comma-separated")
        if self.output_dir is None:
            raise ConversionError("--output_dir is required")
        self.output_dir = Path(self.output_dir)

    @property
    def roots(self) -> list[Path]:
        return [Path(d.strip()) for d in self.datasets.split(",") if d.strip()]
