"""`autotraces-convert --executor=datatrove|slurm`: the same datasets as the local executor, from world bags,
resumable after a crash, and Slurm jobs that a scheduler (played here by running the submitted command)
turns into the same output."""

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets import LeRobotDataset

import conversion.datatrove_pipeline as datatrove_pipeline
from conversion.config import ConvertConfig, SlurmOptions
from conversion.convert import convert, main
from conversion.errors import ConversionError
from lerobot_autotraces.world import WorldConfig, generate
from tests.fixtures import episode_sources, refusal


@pytest.fixture(scope="module")
def world_bags(tmp_path_factory):
    """Four SCAND-style bags of the synthetic world (12 s episodes)."""
    raw = tmp_path_factory.mktemp("world") / "scand"
    world = WorldConfig(output_dir=raw, format="scand", episodes=4, families="corridor,street", seed=5)
    generate(replace(world, max_duration_s=12.0))
    return raw


def _config(raw: Path, out: Path, **overrides) -> ConvertConfig:
    settings = dict(
        source="scand",
        raw_dir=raw,
        output_dir=out,
        use_videos=False,
        test_fraction=0.25,
        val_fraction=0.25,
        min_segment_frames=5,
    )
    return ConvertConfig(**(settings | overrides))


def _frames(root: Path) -> dict[str, np.ndarray]:
    """Every column of every frame, images decoded, in dataset order."""
    dataset = LeRobotDataset("local/check", root=root)
    items = [dataset[i] for i in range(len(dataset))]
    keys = ["observation.images.front", "observation.state", "action", "pose", "episode_index", "frame_index"]
    return {key: np.stack([np.asarray(item[key]) for item in items]) for key in keys}


def assert_same_conversion(a: Path, b: Path) -> None:
    report_a, report_b = (json.loads((root / "conversion_report.json").read_text()) for root in (a, b))
    assert report_a["splits"] == report_b["splits"]
    assert [(f["name"], f["status"], f["split"]) for f in report_a["files"]] == [
        (f["name"], f["status"], f["split"]) for f in report_b["files"]
    ]
    for split, counts in report_a["splits"].items():
        if not counts["written"]:
            continue
        assert episode_sources(a / split) == episode_sources(b / split)
        frames_a, frames_b = _frames(a / split), _frames(b / split)
        assert len(frames_a["action"]) == counts["frames"]
        for key, values in frames_a.items():
            np.testing.assert_array_equal(values, frames_b[key], err_msg=f"{split} {key}")


@pytest.mark.slow
def test_datatrove_writes_what_the_local_executor_writes(world_bags, tmp_path):
    local = convert(_config(world_bags, tmp_path / "local"))
    assert all(local["splits"][split]["written"] for split in ("train", "val", "test"))
    report = convert(_config(world_bags, tmp_path / "dt", executor="datatrove", tasks=2, workers=2))
    assert report["files_converted"] == 4
    assert_same_conversion(tmp_path / "local", tmp_path / "dt")
    work = tmp_path / "dt.datatrove"
    # Shards consumed; logs and the marker that lets the next run replace them kept.
    assert sorted(p.name for p in work.iterdir()) == [datatrove_pipeline.WORK_MARKER, "logs"]
    assert sorted(p.name for p in (work / "logs" / "completions").iterdir()) == ["00000", "00001"]
    # A new run into another OUT starts over: the old completion markers do not skip its tasks.
    again = convert(_config(world_bags, tmp_path / "dt", executor="datatrove", tasks=2, overwrite=True))
    assert again["splits"] == report["splits"]


@pytest.mark.slow
def test_a_crashed_run_resumes_and_converts_only_what_is_missing(world_bags, tmp_path, monkeypatch):
    real = datatrove_pipeline.convert_recording
    converted: list[str] = []

    def crash_on_third(recording, root, settings):
        if recording.name == sorted(p.stem for p in world_bags.glob("*.bag"))[2]:
            raise RuntimeError("worker lost")
        converted.append(recording.name)
        return real(recording, root, settings)

    monkeypatch.setattr(datatrove_pipeline, "convert_recording", crash_on_third)
    cfg = _config(world_bags, tmp_path / "out", executor="datatrove", tasks=4, workers=1)
    with pytest.raises(ConversionError, match="rerun the same command to resume"):
        convert(cfg)
    assert not (tmp_path / "out").exists()  # nothing published, nothing that looks complete
    work = tmp_path / "out.datatrove"
    assert sorted(p.name for p in (work / "entries").iterdir()) == ["00000.json", "00001.json"]
    first = list(converted)
    assert len(first) == 2
    # The second shard is damaged on disk: its task was marked complete, yet it is redone.
    (work / "shards" / "00001" / "meta" / "info.json").unlink()
    converted.clear()

    def record(recording, root, settings):
        converted.append(recording.name)
        return real(recording, root, settings)

    monkeypatch.setattr(datatrove_pipeline, "convert_recording", record)
    report = convert(cfg)
    assert converted == [first[1], *sorted(p.stem for p in world_bags.glob("*.bag"))[2:]]
    assert report["files_converted"] == 4
    convert(_config(world_bags, tmp_path / "local"))
    assert_same_conversion(tmp_path / "local", tmp_path / "out")


def test_a_work_folder_of_other_settings_is_refused(world_bags, tmp_path, monkeypatch):
    monkeypatch.setattr(datatrove_pipeline, "convert_recording", _raise)
    with pytest.raises(ConversionError):
        convert(_config(world_bags, tmp_path / "out", executor="datatrove", tasks=2))
    with pytest.raises(ConversionError, match=r"other fps, tasks; rerun it with the same options"):
        convert(_config(world_bags, tmp_path / "out", executor="datatrove", tasks=3, fps=2))


def test_log_folders_the_converter_did_not_write_are_kept(world_bags, tmp_path):
    work = tmp_path / "job"
    (work / "slurm_logs").mkdir(parents=True)  # e.g. the user's own sbatch output
    (work / "slurm_logs" / "job.out").write_text("mine")
    with pytest.raises(ConversionError, match="log folders this converter did not write"):
        convert(_config(world_bags, tmp_path / "out", executor="datatrove", tasks=2, work_dir=work))
    assert (work / "slurm_logs" / "job.out").read_text() == "mine"


def _raise(*args):
    raise RuntimeError("stop")


@pytest.mark.slow
def test_slurm_submits_conversion_then_aggregation_and_its_jobs_write_the_output(world_bags, tmp_path):
    """A stand-in `sbatch` records the scripts; running each job's command as Slurm would gives OUT."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    calls = tmp_path / "sbatch_calls.jsonl"
    sbatch = bin_dir / "sbatch"
    sbatch.write_text(
        f"#!{sys.executable}\n"
        "import json, sys\n"
        f"with open({str(calls)!r}, 'a') as calls:\n"
        "    calls.write(json.dumps({'args': sys.argv[1:-1], 'script': open(sys.argv[-1]).read()}) + '\\n')\n"
        f"print(f'Submitted batch job {{100 + len(open({str(calls)!r}).readlines())}}')\n"
    )
    sbatch.chmod(0o755)
    scontrol = bin_dir / "scontrol"  # `scontrol show hostnames`, which datatrove asks inside a job
    scontrol.write_text("#!/bin/sh\necho node1\n")
    scontrol.chmod(0o755)
    out = tmp_path / "out"
    args = [
        "--source=scand",
        f"--raw_dir={world_bags}",
        f"--output_dir={out}",
        "--use_videos=false",
        "--test_fraction=0.25",
        "--val_fraction=0.25",
        "--min_segment_frames=5",
        "--executor=slurm",
        "--tasks=2",
        "--slurm.partition=cpu",
        "--slurm.time=01:00:00",
        "--slurm.cpus_per_task=4",
        "--slurm.mem_per_cpu_gb=8",
    ]
    env = {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}", "HF_HUB_OFFLINE": "1"}
    run = subprocess.run(
        [sys.executable, "-c", "from conversion.convert import main; main()", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    # Four jobs, numbered 101.. in order: the conversion array, its stats merge, the aggregation, its stats.
    submitted = [json.loads(line) for line in calls.read_text().splitlines()]
    pipelines = [job for job in submitted if "launch_pickled_pipeline" in job["script"]]
    assert [submitted.index(job) for job in pipelines] == [0, 2] and not out.exists()
    assert "Submitted Slurm job 103" in run.stderr
    conversion, aggregation = (job["script"] for job in pipelines)
    for directive in ("--partition=cpu", "--time=01:00:00", "--cpus-per-task=4", "--mem-per-cpu=8G"):
        assert f"#SBATCH {directive}" in conversion and f"#SBATCH {directive}" in aggregation
    assert "#SBATCH --array=0-1" in conversion and "#SBATCH --array=0-0" in aggregation
    assert "--dependency=afterok:101" in pipelines[1]["args"]
    # The scheduler's part: each array task runs the script's pipeline with its SLURM_ARRAY_TASK_ID.
    work = tmp_path / "out.datatrove"
    for logs, ranks in (("logs", 2), ("logs_aggregate", 1)):
        for rank in range(ranks):
            job = subprocess.run(
                [Path(sys.executable).parent / "launch_pickled_pipeline", work / logs / "executor.pik"],
                env={**env, "SLURM_ARRAY_TASK_ID": str(rank), "RUN_OFFSET": "0", "SLURM_NODELIST": "node1"},
                capture_output=True,
                text=True,
                timeout=300,
            )
            assert job.returncode == 0, job.stderr[-3000:]
    convert(_config(world_bags, tmp_path / "local"))
    assert_same_conversion(tmp_path / "local", out)


def test_slurm_needs_a_partition(tmp_path, capsys):
    args = ["--source=scand", f"--raw_dir={tmp_path}", "--output_dir=o", "--executor=slurm"]
    assert (
        refusal(capsys, main, args)
        == "autotraces-convert: --executor=slurm needs --slurm.partition=<partition>"
    )


def test_convert_refuses_slurm_rather_than_running_it_here(world_bags, tmp_path):
    cfg = _config(world_bags, tmp_path / "out", executor="slurm", slurm=SlurmOptions(partition="cpu"))
    with pytest.raises(ConversionError, match="submit_to_slurm"):
        convert(cfg)
    assert not (tmp_path / "out").exists() and not (tmp_path / "out.datatrove").exists()
