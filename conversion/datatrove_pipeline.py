"""`--executor=datatrove|slurm`: conversion as a datatrove pipeline, one task per shard of recordings.

The work folder (`--work_dir`, default OUT.datatrove) keeps what a rerun needs: each recording's shard
dataset and report entry, datatrove's task logs and completion markers, and the settings they were made
with. A rerun skips the tasks datatrove marked complete and, inside the others, every recording whose
shard is written and validated; a final step merges the shards exactly as the local executor does (so
both write the same datasets), publishes OUT atomically and removes the shards (the logs stay).
"""

import json
import logging
import os
import shutil
import time
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from lerobot_autotraces.dataset_contract import IMAGE_KEY, STATE_KEY

from . import output
from .config import ConvertConfig
from .errors import ConversionError
from .pipeline import MACHINE_SETTINGS, ShardPlan, assemble, fault, plan, worker_pool
from .recording import Recording
from .shard import ShardSettings, convert_recording

try:
    from datatrove.executor import LocalPipelineExecutor, SlurmPipelineExecutor
    from datatrove.pipeline.base import PipelineStep
except ImportError as err:  # an optional extra
    raise ConversionError(
        "--executor=datatrove and --executor=slurm need datatrove: "
        "pip install 'lerobot_policy_autotraces[datatrove]'"
    ) from err

logger = logging.getLogger(__name__)

SETTINGS_FILE = "settings.json"
# What a report entry's status can be (convert_recording's results).
ENTRY_STATUSES = ("converted", "failed", "empty")
# What a finished run leaves in the work folder; a new run clears them (old completion markers included).
LOG_FOLDERS = ("logs", "logs_aggregate", "slurm_logs")
# Marks a work folder as this converter's, so that its log folders may be replaced by a later run.
WORK_MARKER = "autotraces-work.txt"


class WorkFolder:
    """Paths of the work folder; a recording's shard and entry are named by its index among all found."""

    def __init__(self, root: Path) -> None:
        self.root = root

    def shard(self, index: int) -> Path:
        return self.root / "shards" / f"{index:05d}"

    def entry(self, index: int) -> Path:
        return self.root / "entries" / f"{index:05d}.json"

    @property
    def logs(self) -> Path:
        return self.root / "logs"

    @property
    def aggregate_logs(self) -> Path:
        return self.root / "logs_aggregate"

    def completed_entry(self, index: int) -> dict[str, Any] | None:
        """The recording's report entry if its shard is written and matches it (None: convert it again)."""
        return self.shard_state(index)[0]

    def shard_state(self, index: int) -> tuple[dict[str, Any] | None, str | None]:
        """(the finished entry, None), or (None, why the recording is converted again: None when it
        simply never finished). A damaged entry or shard (not JSON, truncated parquet, counts that
        disagree) is redone, never merged: its data could not be trusted."""
        path = self.entry(index)
        if not path.is_file():
            return None, None
        entry = _read_json(path)
        if not isinstance(entry, dict) or entry.get("status") not in ENTRY_STATUSES:
            return None, f"{path} is not a report entry (not JSON, or no known status)"
        if entry["status"] != "converted":
            return entry, None  # failed and empty files are results too
        shard = self.shard(index)
        info = _read_json(shard / "meta" / "info.json")
        if not isinstance(info, dict):
            return None, f"{shard / 'meta' / 'info.json'} is missing or not JSON"
        if (info.get("total_episodes"), info.get("total_frames")) != (
            entry.get("episodes"),
            entry.get("frames"),
        ):
            return None, f"{shard} holds other episode or frame counts than {path}"
        rows = 0
        tables = sorted(shard.rglob("*.parquet"))
        for table in tables:
            try:
                metadata = pq.read_metadata(table)
            except (OSError, ValueError, pa.ArrowException) as err:  # truncated or damaged
                return None, f"{table} is damaged ({type(err).__name__}: {' '.join(str(err).split())})"
            if table.is_relative_to(shard / "data"):
                rows += metadata.num_rows
        if not any(t.is_relative_to(shard / "data") for t in tables) or rows != entry["frames"]:
            return None, f"{shard / 'data'} holds {rows} frames, not the {entry['frames']} of {path}"
        return entry, None

    def shard_problem(self, index: int, settings: ShardSettings) -> str | None:
        """How a finished shard contradicts this run's settings (None: it does not), read from its
        info.json: a state width of another --history, another image size, frame rate or storage."""
        info = _read_json(self.shard(index) / "meta" / "info.json")
        features = info.get("features", {}) if isinstance(info, dict) else {}
        state = (features.get(STATE_KEY) or {}).get("shape")
        width, height = settings.image_size
        wanted = {
            f"'{STATE_KEY}' shape": (list(state or []), [2 * settings.history_length + 2]),
            f"'{IMAGE_KEY}' shape": (
                list((features.get(IMAGE_KEY) or {}).get("shape") or []),
                [height, width, 3],
            ),
            f"'{IMAGE_KEY}' storage": (
                (features.get(IMAGE_KEY) or {}).get("dtype"),
                "video" if settings.use_videos else "image",
            ),
            "fps": (info.get("fps") if isinstance(info, dict) else None, settings.sampling.fps),
        }
        differ = [
            f"{name} {have} (this run: {want})" for name, (have, want) in wanted.items() if have != want
        ]
        return "; ".join(differ) or None

    def write_entry(self, index: int, entry: dict[str, Any]) -> None:
        """Written after the shard and atomically: an entry on disk means its shard is complete."""
        path = self.entry(index)
        path.parent.mkdir(parents=True, exist_ok=True)
        temporary = path.with_suffix(f".tmp-{os.getpid()}")
        temporary.write_text(json.dumps(entry, default=float))
        os.replace(temporary, path)


def _read_json(path: Path) -> Any:
    """The JSON in `path`, or None when it is missing or not JSON."""
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None


def task_ranges(count: int, tasks: int) -> list[range]:
    """Contiguous, near-equal runs of `count` shards for `tasks` tasks (recording order is kept)."""
    return [range(rank * count // tasks, (rank + 1) * count // tasks) for rank in range(tasks)]


class ConvertShards(PipelineStep):
    """A datatrove task: convert its run of recordings, each into its own shard, skipping finished ones."""

    name = "autotraces-convert shards"
    type = "AutoTraces"

    def __init__(self, cfg: ConvertConfig, shard_plan: ShardPlan, work: Path) -> None:
        super().__init__()
        self.cfg, self.shard_plan, self.work = cfg, shard_plan, work

    def run(self, data: Any = None, rank: int = 0, world_size: int = 1) -> None:
        folder, settings = WorkFolder(self.work), self.cfg.shard_settings()
        ids = self.shard_plan.shard_ids
        for position in task_ranges(len(ids), world_size)[rank]:
            index = ids[position]
            entry, damage = folder.shard_state(index)
            if damage is not None:
                logger.warning("Converting %s again: %s", self.shard_plan.recordings[index].name, damage)
            if entry is None:
                shutil.rmtree(folder.shard(index), ignore_errors=True)
                entry = convert_recording(self.shard_plan.recordings[index], folder.shard(index), settings)
                folder.write_entry(index, entry)
                self.stat_update("converted")
            else:
                self.stat_update("already done")
            if self.cfg.on_error == "fail" and (reason := fault(entry)):
                raise ConversionError(reason)


class AggregateSplits(PipelineStep):
    """The final step: merge every shard into OUT's splits and write the report (one task)."""

    name = "autotraces-convert aggregate"
    type = "AutoTraces"

    def __init__(self, cfg: ConvertConfig, shard_plan: ShardPlan, work: Path) -> None:
        super().__init__()
        self.cfg, self.shard_plan, self.work = cfg, shard_plan, work
        self.submitted_at = time.time()  # the report's wall time counts from the submission

    def run(self, data: Any = None, rank: int = 0, world_size: int = 1) -> None:
        start = time.perf_counter() - (time.time() - self.submitted_at)
        aggregate(self.cfg, self.shard_plan, self.work, start)


def check_resumed_shards(cfg: ConvertConfig, shard_plan: ShardPlan, work: Path) -> None:
    """Refuse, naming the recording and each setting, finished shards made with other settings than this
    run's (a work folder whose settings.json was edited): merged, they would publish a dataset whose
    navigation.json contradicts its own features."""
    folder, settings = WorkFolder(work), cfg.shard_settings()
    for index in shard_plan.shard_ids:
        entry = folder.completed_entry(index)
        if entry is None or entry["status"] != "converted":
            continue
        if problem := folder.shard_problem(index, settings):
            raise ConversionError(
                f"{folder.shard(index)} (recording {shard_plan.recordings[index].name}) was made with other "
                f"settings: {problem}; {work / SETTINGS_FILE} does not say what its shards were made with. "
                f"Delete {work} to start over"
            )


def aggregate(cfg: ConvertConfig, shard_plan: ShardPlan, work: Path, start: float) -> dict[str, Any]:
    check_resumed_shards(cfg, shard_plan, work)
    folder = WorkFolder(work)
    results, missing = {}, []
    for index in shard_plan.shard_ids:
        entry = folder.completed_entry(index)
        if entry is None:
            missing.append(shard_plan.recordings[index].name)
        else:
            results[index] = entry
    if missing:
        raise ConversionError(
            f"{len(missing)} recordings have no finished shard in {work} (first: {missing[0]}); "
            "rerun the same command to convert them"
        )
    out = cfg.output_dir.resolve()
    partial = output.begin(out, cfg.overwrite)
    try:
        shards = {index: folder.shard(index) for index in shard_plan.shard_ids}
        with worker_pool(max(1, min(cfg.workers, len(shards)))) as pool:
            report = assemble(cfg, shard_plan, results, shards, partial, pool, start, keep_shards=True)
        output.publish(partial, out)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    for done in ("shards", "entries", SETTINGS_FILE):
        (shutil.rmtree if (work / done).is_dir() else Path.unlink)(work / done)
    return report


def _prepare(cfg: ConvertConfig, shard_plan: ShardPlan, tasks: int) -> Path:
    """The work folder for these settings: created, or resumed when it was made with the same ones."""
    work = cfg.datatrove_dir
    settings = {k: v for k, v in cfg.settings().items() if k not in MACHINE_SETTINGS}
    settings |= {"tasks": tasks, "recordings": [r.name for r in shard_plan.recordings]}
    path = work / SETTINGS_FILE
    if work.exists() and not work.is_dir():
        raise ConversionError(f"--work_dir={work} is a file, not a folder")
    if path.is_file():
        previous = _read_json(path)
        if not isinstance(previous, dict):
            raise ConversionError(
                f"{path} is not a JSON object (damaged or edited): it no longer says what the shards in "
                f"{work} were made with; delete that folder to start over"
            )
        changed = sorted(k for k in previous.keys() | settings.keys() if previous.get(k) != settings.get(k))
        if changed:
            raise ConversionError(
                f"{work} holds an interrupted conversion made with other {', '.join(changed)}; "
                "rerun it with the same options, or delete that folder to start over"
            )
        logger.info("Resuming the conversion in %s", work)
        return work
    if work.exists() and any(p.name not in (*LOG_FOLDERS, WORK_MARKER) for p in work.iterdir()):
        raise ConversionError(f"{work} exists and is not a conversion work folder; choose another --work_dir")
    if work.exists() and any(work.iterdir()) and not (work / WORK_MARKER).is_file():
        raise ConversionError(
            f"{work} holds log folders this converter did not write ({', '.join(LOG_FOLDERS)} are replaced "
            "on each run); choose another --work_dir"
        )
    for logs in LOG_FOLDERS:  # a finished run's: their completion markers would skip this run's tasks
        shutil.rmtree(work / logs, ignore_errors=True)
    work.mkdir(parents=True, exist_ok=True)
    (work / WORK_MARKER).write_text("Written by autotraces-convert; the next run replaces its logs.\n")
    path.write_text(json.dumps(settings, indent=2))
    return work


def _executor_plan(cfg: ConvertConfig, recordings: list[Recording] | None) -> tuple[ShardPlan, Path, int]:
    output.check_target(cfg.output_dir.resolve(), cfg.overwrite)
    shard_plan = plan(cfg, recordings)
    tasks = max(1, min(cfg.tasks or len(shard_plan.shard_ids), len(shard_plan.shard_ids)))
    work = _prepare(cfg, shard_plan, tasks)
    check_resumed_shards(cfg, shard_plan, work)  # before any task runs
    return shard_plan, work, tasks


def _reopen_invalid_tasks(work: Path, shard_plan: ShardPlan, tasks: int) -> None:
    """Drop the completion marker of a task whose shards no longer validate, so datatrove reruns it."""
    folder = WorkFolder(work)
    for rank, positions in enumerate(task_ranges(len(shard_plan.shard_ids), tasks)):
        marker = folder.logs / "completions" / f"{rank:05d}"
        if marker.is_file() and any(
            folder.completed_entry(shard_plan.shard_ids[p]) is None for p in positions
        ):
            logger.warning("Task %d was complete but a shard of it is missing or damaged: redoing it", rank)
            marker.unlink()


def convert_with_datatrove(cfg: ConvertConfig, recordings: list[Recording] | None = None) -> dict[str, Any]:
    """Run the conversion tasks with datatrove's LocalPipelineExecutor, then aggregate; returns the report."""
    start = time.perf_counter()
    shard_plan, work, tasks = _executor_plan(cfg, recordings)
    _reopen_invalid_tasks(work, shard_plan, tasks)
    executor = LocalPipelineExecutor(
        pipeline=[ConvertShards(cfg, shard_plan, work)],
        tasks=tasks,
        workers=min(cfg.workers, tasks),
        logging_dir=str(WorkFolder(work).logs),
        start_method="spawn",
    )
    try:
        executor.run()
    except ConversionError:
        raise
    except Exception as err:
        raise ConversionError(
            f"a conversion task failed ({type(err).__name__}: {err}); its log is under "
            f"{WorkFolder(work).logs / 'logs'}; rerun the same command to resume"
        ) from err
    return aggregate(cfg, shard_plan, work, start)


def submit_to_slurm(cfg: ConvertConfig) -> str:
    """Submit the conversion tasks and, depending on them, the aggregation job; returns the latter's id."""
    shard_plan, work, tasks = _executor_plan(cfg, None)
    _reopen_invalid_tasks(work, shard_plan, tasks)
    slurm, folder = cfg.slurm, WorkFolder(work)
    common = {
        "time": slurm.time,
        "partition": slurm.partition,
        "mem_per_cpu_gb": slurm.mem_per_cpu_gb,
        "qos": slurm.qos,
        "env_command": slurm.env_command,
        "slurm_logs_folder": str(slurm.logs_dir or work / "slurm_logs"),
    }
    conversion = SlurmPipelineExecutor(
        pipeline=[ConvertShards(cfg, shard_plan, work)],
        tasks=tasks,
        cpus_per_task=slurm.cpus_per_task,
        job_name=slurm.job_name,
        logging_dir=str(folder.logs),
        **common,
    )
    aggregation = SlurmPipelineExecutor(
        pipeline=[AggregateSplits(cfg, shard_plan, work)],
        tasks=1,
        cpus_per_task=max(slurm.cpus_per_task, cfg.workers),
        job_name=f"{slurm.job_name}-aggregate",
        logging_dir=str(folder.aggregate_logs),
        depends=conversion,
        **common,
    )
    aggregation.run()
    return str(aggregation.job_id)
