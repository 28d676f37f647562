"""`autotraces-convert`: raw navigation recordings -> OUT/train, OUT/val and OUT/test LeRobotDatasets.

    autotraces-convert --source=scand --raw_dir=raw/scand --output_dir=data/scand --workers=8

Each recording converts into a shard dataset, in this machine's worker processes (`--executor=local`) or
as datatrove tasks (`--executor=datatrove` locally, `--executor=slurm` on a cluster; resumable); the
shards of each split are then merged with LeRobot's `aggregate_datasets`. The Python API is
`convert(cfg)`, which returns the report.
"""

import logging
import shutil
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

from tqdm import tqdm

from lerobot_autotraces.cli import command

from . import output
from .config import ConvertConfig
from .errors import ConversionError
from .hub_push import push_splits
from .pipeline import assemble, fault, plan, worker_pool
from .recording import Recording
from .shard import ShardSettings, convert_recording

logger = logging.getLogger(__name__)


def _run_shards(
    pool: ProcessPoolExecutor | None, jobs: list[tuple[Recording, Path]], settings: ShardSettings, fail: bool
) -> list[dict[str, Any]]:
    """Convert every recording into its shard; results in job order. Stops early under --on_error=fail."""
    results: list[dict[str, Any]] = [{}] * len(jobs)
    with tqdm(total=len(jobs), desc="recordings", unit="file", position=0) as overall:

        def collect(i: int, entry: dict[str, Any]) -> None:
            results[i] = entry
            overall.update()
            if fail and (reason := fault(entry)):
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


def convert(cfg: ConvertConfig, recordings: list[Recording] | None = None) -> dict[str, Any]:
    """Convert `cfg.raw_dir` (or the given readers) into OUT/train, OUT/val and OUT/test; returns the report.

    Raises ConversionError for unusable options or input, and for the first fault under --on_error=fail;
    OUT is then left as it was. `--executor=slurm` only submits jobs, so it goes through
    `datatrove_pipeline.submit_to_slurm` (as `autotraces-convert` does), not here.
    """
    if cfg.executor == "slurm":
        raise ConversionError("--executor=slurm submits jobs and returns no report: use submit_to_slurm(cfg)")
    if cfg.executor == "datatrove":
        from .datatrove_pipeline import convert_with_datatrove

        return convert_with_datatrove(cfg, recordings)
    start = time.perf_counter()
    out = cfg.output_dir.resolve()
    partial = output.begin(out, cfg.overwrite)
    try:
        shard_plan = plan(cfg, recordings)
        shards = {i: partial / "shards" / f"{i:05d}" for i in shard_plan.shard_ids}
        (partial / "shards").mkdir()
        jobs = [(shard_plan.recordings[i], root) for i, root in shards.items()]
        with worker_pool(max(1, min(cfg.workers, len(jobs)))) as pool:
            entries = _run_shards(pool, jobs, cfg.shard_settings(), cfg.on_error == "fail")
            results = dict(zip(shards, entries, strict=True))
            report = assemble(cfg, shard_plan, results, shards, partial, pool, start)
        output.publish(partial, out)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    return report


def _log_report(cfg: ConvertConfig, report: dict[str, Any]) -> None:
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


@command("autotraces-convert", bad_input=(ConversionError,))
def main(cfg: ConvertConfig) -> None:
    if cfg.executor == "slurm":
        from .datatrove_pipeline import submit_to_slurm

        job_id = submit_to_slurm(cfg)
        logger.info(
            "Submitted Slurm job %s (aggregation, after the conversion tasks); the report will be %s",
            job_id,
            cfg.output_dir / output.REPORT_FILE,
        )
        return
    report = convert(cfg)
    _log_report(cfg, report)
    if cfg.push_to_hub:
        for repo_id in push_splits(cfg.output_dir, report, cfg.raw_dir, cfg.private):
            logger.info("Pushed https://huggingface.co/datasets/%s", repo_id)


if __name__ == "__main__":
    main()
