"""The speed benchmark scripts run end to end and write the figures BENCHMARKS.md is filled from."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.fixtures import build

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def _run(script: str, *args: str, backbone: str | None = "tiny") -> None:
    result = subprocess.run(
        [sys.executable, str(BENCHMARKS / script), *([f"--backbone={backbone}"] if backbone else []), *args],
        capture_output=True,
        text=True,
        timeout=600,
        env=dict(os.environ, HF_HUB_OFFLINE="1"),
    )
    assert result.returncode == 0, result.stderr[-3000:]


@pytest.mark.slow
def test_decoding_benchmark_measures_correct_responses(tmp_path):
    out = tmp_path / "decoding.json"
    _run("decoding.py", "--repeats=1", "--step_repeats=2", f"--output={out}")
    result = json.loads(out.read_text())
    # A correct point answer is <point_start> <point>xT <point_end> EOS.
    assert result["tpr"]["point"] == {str(t): t + 3 for t in (5, 10, 15, 20)}
    assert all(result["tpr"]["text"][str(t)] > t + 3 for t in (5, 10, 15, 20))
    assert set(result["latency_s"]) == {"point", "text"} and set(result["throughput"]) == {"point", "text"}
    assert set(result["throughput"]["point"]) == {"1", "2", "4", "8"}
    assert len(result["steps"]["cached_s"]) == len(result["steps"]["recomputed_s"]) == 20
    steps = result["loop_steps"]  # interleaved repeats: a point step against a text one, step 20 against 1
    assert steps["point_over_text"]["n"] == steps["step_20_over_step_1"]["n"] == 2
    assert len(steps["per_step_ms"]["point"]) == len(steps["per_step_ms"]["text"]) == 20
    assert (
        0
        < steps["point_over_text"]["min"]
        <= steps["point_over_text"]["median"]
        <= steps["point_over_text"]["max"]
    )


@pytest.mark.slow
def test_training_step_benchmark_pairs_both_steps(tmp_path):
    out = tmp_path / "training_step.json"
    _run("training_step.py", "--repeats=2", f"--output={out}")
    result = json.loads(out.read_text())
    assert len(result["autotraces_steps_s"]) == len(result["plain_backbone_steps_s"]) == 2
    assert len(result["autotraces_without_frame_cache_steps_s"]) == 2
    assert result["sequence_length"] > 0 and result["autotraces_step_s"] > 0
    assert result["tokens"] == result["batch_size"] * result["sequence_length"]
    assert 0 < result["answer_tokens"] < result["tokens"] - result["video_tokens"] - result["padding_tokens"]
    for step in ("autotraces", "plain_backbone"):
        rate = result[step]
        assert rate["tokens_per_s"] == pytest.approx(rate["samples_per_s"] * result["sequence_length"])


@pytest.mark.slow
def test_replan_latency_benchmark_splits_each_replan(tmp_path):
    out = tmp_path / "replan_latency.json"
    _run("replan_latency.py", "--steps=3", "--warmup=1", "--video_frames=3", f"--output={out}")
    result = json.loads(out.read_text())
    assert set(result["variants"]) == {
        "live, merged",
        "live, unmerged",
        "recomputed, merged",
        "recomputed, unmerged",
    }
    for variant in result["variants"].values():
        assert len(variant["per_replan_s"]) == 3
        assert variant["executed_share"] == 1.0  # every forced answer is the well-formed one
        parts = sum(variant[p]["p50"] for p in ("preprocess", "vision", "prefill", "decode"))
        assert variant["vision"]["p50"] > 0 and variant["prefill"]["p50"] > 0 and parts > 0
    assert result["peak_rss_mib"] > 0


@pytest.mark.slow
def test_gpu_check_runs_its_phases_on_a_cpu(tmp_path):
    """The CUDA check's code on the tiny shape: training, the 4-bit phase's reason, decoding."""
    out = tmp_path / "gpu_check.json"
    result = subprocess.run(
        [sys.executable, str(BENCHMARKS / "gpu_check.py"), "--device=cpu", "--shape=tiny", "--quick=true",
         f"--work_dir={tmp_path / 'work'}", f"--output={out}"],
        capture_output=True, text=True, timeout=600, env=dict(os.environ, HF_HUB_OFFLINE="1"),
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    figures = json.loads(out.read_text())
    assert figures["train_bf16"]["step_s"] > 0 and len(figures["train_bf16"]["steps_s"]) == 3
    assert "needs CUDA and bitsandbytes" in figures["train_qlora"]["skipped"]
    assert set(figures["decoding"]) == {"point_T10", "point_T20", "text_T10"}
    tokens = {name: phase["tokens"] for name, phase in figures["decoding"].items()}
    assert tokens["point_T10"] == 13 and tokens["point_T20"] == 23 and tokens["text_T10"] > 23
    assert (tmp_path / "work" / "backbone_tiny_quick" / "config.json").is_file()


@pytest.mark.slow
def test_trajectory_throughput_times_each_checkpoints_own_answers(sample_dataset_root, tmp_path):
    checkpoints = {}
    for mode in ("point", "text"):
        policy, pre, post, _ = build(sample_dataset_root, trajectory_mode=mode)
        checkpoints[mode] = tmp_path / mode
        for part in (policy, pre, post):
            part.save_pretrained(checkpoints[mode])
    out = tmp_path / "throughput.json"
    _run(
        "trajectory_throughput.py",
        f"--point_checkpoint={checkpoints['point']}",
        f"--text_checkpoint={checkpoints['text']}",
        f"--dataset_root={sample_dataset_root}",
        "--horizons=[2,4]",
        "--batch_sizes=[1,3]",
        "--repeats=1",
        f"--output={out}",
        backbone=None,
    )
    modes = json.loads(out.read_text())["modes"]
    assert set(modes) == {"point", "text"}
    for entry in modes.values():
        assert set(entry["results"]) == {"batch1_T2", "batch1_T4", "batch3_T2", "batch3_T4"}
        for row in entry["results"].values():
            parts = row["vision_s"] + row["prefill_s"] + row["decode_s"]
            assert row["trajectories_per_s"] > 0 and 0 < row["prefill_share"] < 1
            assert parts == pytest.approx(row["total_s"]) and row["decode_s"] > 0 and row["tokens"] >= 1


def test_steering_benchmark_keeps_two_checkpoints_of_one_name_apart(tmp_path, monkeypatch):
    """Both end in checkpoints/last/pretrained_model: each must drive in its own folder, or the second
    would silently reuse the first one's drives."""
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    from steer_ceilings import _folder_name

    first, second = (tmp_path / run / "checkpoints" / "last" / "pretrained_model" for run in ("a", "b"))
    assert _folder_name(str(first)) != _folder_name(str(second))
    assert _folder_name(str(first)).startswith("last_pretrained_model_")
    assert _folder_name(str(first)) == _folder_name(
        str(tmp_path / "a" / "checkpoints" / ".." / "checkpoints" / "last" / "pretrained_model")
    )


@pytest.mark.slow
def test_sensitivity_pass_benchmark_times_both_passes_and_finds_them_equal(sample_dataset_root, tmp_path):
    policy, pre, post, _ = build(sample_dataset_root, trajectory_mode="point")
    for part in (policy, pre, post):
        part.save_pretrained(tmp_path / "point")
    out = tmp_path / "pass"
    _run(
        "sensitivity_pass.py",
        f"--policy_path={tmp_path / 'point'}",
        f"--dataset_root={sample_dataset_root}",
        "--samples=4",
        "--batch_size=8",
        "--horizons=[2,4]",
        f"--output_dir={out}",
        backbone=None,
    )
    result = json.loads((out / "sensitivity_pass.json").read_text())
    assert set(result["seconds"]) == {"no_pass", "stacked", "one_call_per_variant"}
    assert all(seconds > 0 for seconds in result["seconds"].values())
    assert result["largest_displacement_difference_m"] < 1e-4
    assert set(result["displacement_m"]) == {"2", "4"}
