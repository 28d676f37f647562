import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from lerobot_autotraces.suites.benchmark import run_benchmark
from lerobot_autotraces.suites.claims import ClaimSpec
from lerobot_autotraces.suites.closed_loop_suite import ClosedLoopSpec
from lerobot_autotraces.suites.configuration_suite import BenchmarkConfig, DatasetSpec, MethodSpec
from lerobot_autotraces.suites.training_runs import logged_step
from tests.fixtures import TINY_ACT_ARGS, TRAIN_ARGS

TINY_TRAIN = [*TRAIN_ARGS, "--steps=2", "--save_freq=2"]


@pytest.mark.slow
def test_suite_trains_evaluates_combines_and_resumes(sample_dataset_root, tmp_path):
    data = DatasetSpec(name="sample", root=sample_dataset_root, repo_id="local/sample")
    tiny_autotraces = ["--policy.type=autotraces", "--policy.backbone=tiny", "--policy.video_frames=2"]
    cfg = BenchmarkConfig(
        name="quick",
        train_dataset=data,
        validation_dataset=data,
        test_datasets=[data],
        output_dir=str(tmp_path),
        max_samples=6,
        batch_size=3,
        methods=[
            # A training stage only: the next method starts from its checkpoint, it is not evaluated.
            MethodSpec(
                name="warm-up",
                evaluate=False,
                train_args=[*tiny_autotraces, *TINY_TRAIN[:-1], "--save_freq=1"],
            ),
            MethodSpec(
                name="autotraces-point",
                learning_curve=True,
                train_args=["--policy.path={checkpoint:warm-up}", *TINY_TRAIN[:-1], "--save_freq=1"],
            ),
            MethodSpec(
                name="act",
                train_args=[*TINY_ACT_ARGS, *TINY_TRAIN],
            ),
            MethodSpec(name="constant_velocity", baseline="constant_velocity"),
        ],
        claims=[ClaimSpec(better="autotraces-point", worse="constant_velocity", source="paper Table 1")],
        # Two families, each its own block of seeds; a closed-loop learning curve on validation seeds.
        closed_loop=ClosedLoopSpec(
            tasks=["corridor", "office"],
            episodes=2,
            batch_size=2,
            episode_time_s=3,
            n_action_steps=2,
            references=["straight_to_goal"],
            learning_curve_episodes=2,
            learning_curve_seed=5000,
            learning_curve_tasks=["corridor"],
        ),
    )
    results = run_benchmark(cfg)
    rows = results["sample"]
    assert [r["policy"] for r in rows] == ["autotraces-point", "act", "constant_velocity"]
    train_config = tmp_path / "runs" / "autotraces-point" / "checkpoints" / "last" / "pretrained_model"
    started_from = json.loads((train_config / "train_config.json").read_text())["policy"]["pretrained_path"]
    assert "warm-up" in started_from
    table = (tmp_path / "sample" / "metrics.md").read_text()
    assert all(f"| {name} |" in table for name in ("autotraces-point", "act", "constant_velocity"))
    assert (tmp_path / "sample" / "cases.png").stat().st_size > 10_000
    assert (tmp_path / "sample" / "l2_vs_horizon.png").is_file()
    summary = json.loads((tmp_path / "benchmark.json").read_text())
    assert summary["results"]["sample"][1]["policy"] == "act"
    claim = summary["claims"]["sample"][0]
    assert claim["horizons"]["5"]["claim"] in ("holds", "does not hold", "within noise")
    assert (
        "| autotraces-point beats constant_velocity (L2) | paper Table 1 | 5 |"
        in (tmp_path / "sample" / "claims.md").read_text()
    )
    curve = summary["learning_curves"]["autotraces-point"]
    assert [point["step"] for point in curve] == [1, 2] and all(p["L2"] is not None for p in curve)
    assert [point["samples"] for point in curve] == [2, 4]  # steps x batch size 2
    assert all(p["spread_ratio"] is not None and p["spread_ratio"] >= 0 for p in curve)  # mean path shows
    assert (tmp_path / "learning_curve.png").stat().st_size > 5_000
    # The closed-loop learning curve of the same run's checkpoints, on validation seeds of its own.
    closed_curve = summary["closed_loop_learning_curves"]["autotraces-point"]
    assert [(p["step"], p["samples"], p["episodes"]) for p in closed_curve] == [(1, 2, 2), (2, 4, 2)]
    assert all(0.0 <= p["success"] <= 1.0 and set(p["tasks"]) == {"corridor"} for p in closed_curve)
    curve_runs = tmp_path / "learning_curves" / "autotraces-point" / "closed_loop" / "corridor"
    for step in ("000001", "000002"):
        episodes = [json.loads(line) for line in (curve_runs / step / "episodes.jsonl").open()]
        assert [episode["seed"] for episode in episodes] == [5000, 5001]
    # Closed loop: per family, the trained methods and the reference drive the same seeded episodes, each
    # method paired with the compared method and with every reference.
    closed = summary["closed_loop"]["tasks"]
    assert list(closed) == ["corridor", "office"]
    for task, runs in closed.items():
        assert set(runs) == {"autotraces-point", "act", "straight_to_goal"}
        assert all(r["seeds"] == [1000, 1001] and r["task"] == task for r in runs.values())
        assert runs["act"]["n_action_steps"] == 2
        assert runs["act"]["comparison"]["to"] == str(tmp_path / "closed_loop" / task / "autotraces-point")
        for name in ("autotraces-point", "act"):
            assert runs[name]["paired"]["straight_to_goal"]["success"]["n"] == 2
            assert (tmp_path / "closed_loop" / task / name / "metrics.json").is_file()
    report = (tmp_path / "closed_loop" / "closed_loop.md").read_text()
    assert "## `corridor` (training families not known)" in report and "## `office`" in report
    assert report.count("Paired differences to `autotraces-point`") == 2
    assert report.count("| act | straight_to_goal |") == 2

    weights = tmp_path / "runs" / "act" / "checkpoints" / "last" / "pretrained_model" / "model.safetensors"
    trained_at = weights.stat().st_mtime_ns
    metrics_file = tmp_path / "eval" / "sample" / "act" / "metrics.json"
    evaluated_at = metrics_file.stat().st_mtime_ns
    # Each phase's wall-clock, so a suite states what each method cost.
    phases = summary["wall_clock"]["phases"]
    assert {"train warm-up", "train act", "evaluate act", "learning curve autotraces-point"} <= set(phases)
    assert {"closed loop corridor act", "closed loop office straight_to_goal"} <= set(phases)
    assert phases["train act"]["seconds"] > 0 and phases["train act"]["finished"]
    assert "| train act |" in (tmp_path / "wall_clock.md").read_text()
    # The kernels and threads that rounded these numbers, so a rerun elsewhere knows what to match.
    kernels = summary["compute_kernels"]
    assert kernels["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert kernels["threads"] == torch.get_num_threads() and kernels["torch"] == torch.__version__
    again = run_benchmark(cfg)
    assert weights.stat().st_mtime_ns == trained_at and metrics_file.stat().st_mtime_ns == evaluated_at
    assert again["sample"] == rows
    # The rerun's checks are a second attempt of each phase, added to the first.
    rerun = json.loads((tmp_path / "benchmark.json").read_text())["wall_clock"]["phases"]
    assert rerun["train act"]["attempts"] == 2
    assert rerun["train act"]["seconds"] >= phases["train act"]["seconds"]


def _wait_for(path, process, timeout_s=300.0):
    deadline = time.monotonic() + timeout_s
    while not path.is_file():
        assert process.poll() is None, "lerobot-train ended before its first checkpoint"
        assert time.monotonic() < deadline, f"no {path} after {timeout_s} s"
        time.sleep(0.05)


@pytest.mark.slow
def test_a_killed_training_is_resumed_not_published(sample_dataset_root, tmp_path):
    data = DatasetSpec(name="sample", root=sample_dataset_root, repo_id="local/sample")
    train_args = [
        "--policy.type=autotraces",
        "--policy.backbone=tiny",
        "--policy.video_frames=2",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        "--batch_size=2",
        "--steps=30",
        "--num_workers=0",
        "--save_freq=2",
    ]
    method = MethodSpec(name="autotraces-point", train_args=train_args)
    run_dir = tmp_path / "runs" / method.name
    command = [
        str(Path(sys.executable).parent / "lerobot-train"),
        *train_args,
        f"--dataset.repo_id={data.repo_id}",
        f"--dataset.root={data.root}",
        f"--output_dir={run_dir}",
    ]
    env = dict(os.environ, HF_HUB_OFFLINE="1")
    process = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        # `last` is linked only after the checkpoint is complete: waiting on it avoids killing in between.
        _wait_for(run_dir / "checkpoints" / "last" / "training_state" / "training_step.json", process)
    finally:
        process.send_signal(signal.SIGKILL)
        process.wait()
    killed_at = json.loads(
        (run_dir / "checkpoints" / "last" / "training_state" / "training_step.json").read_text()
    )
    assert killed_at["step"] < 30

    cfg = BenchmarkConfig(
        train_dataset=data, test_datasets=[data], output_dir=str(tmp_path), max_samples=4, methods=[method]
    )
    results = run_benchmark(cfg)
    state = json.loads(
        (run_dir / "checkpoints" / "last" / "training_state" / "training_step.json").read_text()
    )
    assert state["step"] == 30
    assert results["sample"][0]["horizons"]["10"]["n"] > 0

    # An evaluation that lacks a horizon asked for is not finished: it is run again.
    metrics_file = tmp_path / "eval" / "sample" / method.name / "metrics.json"
    metrics = json.loads(metrics_file.read_text())
    del metrics["horizons"]["10"]
    metrics_file.write_text(json.dumps(metrics))
    again = run_benchmark(cfg)
    assert "10" in again["sample"][0]["horizons"]
    assert "10" in json.loads(metrics_file.read_text())["horizons"]


def test_a_finished_run_is_not_reused_for_other_arguments(tmp_path):
    from lerobot_autotraces.suites.training_runs import _check_same_arguments

    run_dir = tmp_path / "runs" / "point"
    _check_same_arguments("point", ["--steps=2", "--policy.optimizer_lr=0.001"], run_dir)
    _check_same_arguments("point", ["--steps=2", "--policy.optimizer_lr=0.001"], run_dir)  # same: reused
    with pytest.raises(RuntimeError, match="trained with other arguments"):
        _check_same_arguments("point", ["--steps=2", "--policy.optimizer_lr=0.0003"], run_dir)


def test_the_training_progress_bar_reads_lerobot_train_s_step_counter():
    assert logged_step("INFO 2026-12-15 train.py:412 step:20 smpl:40 ep:1 epch:0.56 loss:0.93") == 20
    assert logged_step("step:1K smpl:2K loss:0.1") == 1000 and logged_step("step:2.5K") == 2500
    assert logged_step("Creating dataset; no counter here") is None


@pytest.mark.slow
def test_a_finished_evaluation_is_reused_only_for_what_decided_its_numbers(
    sample_dataset_root, tmp_path, caplog
):
    """Same method, data, samples, horizons: reused. Another baseline under the same name, other samples,
    or a rewritten dataset: evaluated again, and the log says which setting differs."""
    import shutil

    from lerobot_autotraces.suites.evaluation_cache import evaluate_once, evaluation_key

    root = tmp_path / "data"
    shutil.copytree(sample_dataset_root, root)
    data = DatasetSpec(name="sample", root=str(root), repo_id="local/sample")
    cfg = BenchmarkConfig(name="reuse", output_dir=str(tmp_path / "suite"), batch_size=4)
    out = tmp_path / "suite" / "eval" / "sample" / "method"

    def run(baseline="constant_velocity", max_samples=6):
        caplog.clear()
        with caplog.at_level("INFO"):
            key = evaluation_key(None, baseline, data, [5], max_samples, None, None)
            metrics = evaluate_once("method", None, key, data, out, cfg)
        return metrics, caplog.text

    first, _ = run()
    stamp = (out / "metrics.json").stat().st_mtime_ns
    again, _ = run()
    assert again == first and (out / "metrics.json").stat().st_mtime_ns == stamp  # reused
    other, log = run(baseline="goal_line")
    assert "differs in baseline" in log and other["horizons"] != first["horizons"]
    _, log = run(baseline="goal_line", max_samples=4)
    assert "differs in" in log and "max_samples" in log
    info = root / "meta" / "info.json"
    info.write_text(info.read_text())  # the same bytes, rewritten: a dataset that may have changed
    os.utime(info, ns=(stamp + 10**9, stamp + 10**9))
    _, log = run(baseline="goal_line", max_samples=4)
    assert "dataset_fingerprint" in log


@pytest.mark.slow
def test_a_suite_s_sensitivity_samples_size_every_evaluation_and_decide_its_reuse(
    sample_dataset_root, tmp_path, caplog
):
    """`sensitivity_samples` of a suite sizes each method's input-sensitivity pass (0: none) unless the
    method sets its own, and an evaluation made with another size is not reused."""
    from lerobot_autotraces.suites.benchmark import evaluate_method

    data = DatasetSpec(name="sample", root=sample_dataset_root, repo_id="local/sample")
    method = MethodSpec(name="cv", baseline="constant_velocity")
    cfg = BenchmarkConfig(
        name="sens",
        output_dir=str(tmp_path),
        batch_size=4,
        max_samples=6,
        horizons=[5],
        sensitivity_samples=2,
    )
    (metrics,) = evaluate_method(method, None, [data], cfg)
    assert metrics["sensitivity"]["samples"] == 2
    cfg.sensitivity_samples = 0
    with caplog.at_level("INFO"):
        (metrics,) = evaluate_method(method, None, [data], cfg)
    assert metrics["sensitivity"] is None
    assert "differs in sensitivity_samples" in caplog.text
    method.sensitivity_samples = 3  # a method's own size wins over the suite's
    (metrics,) = evaluate_method(method, None, [data], cfg)
    assert metrics["sensitivity"]["samples"] == 3
