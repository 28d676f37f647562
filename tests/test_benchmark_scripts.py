"""The speed benchmark scripts run end to end and write the figures BENCHMARKS.md is filled from."""

import json
import os
import subprocess
import sys
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def _run(script: str, *args: str) -> None:
    result = subprocess.run(
        [sys.executable, str(BENCHMARKS / script), "--backbone=tiny", *args],
        capture_output=True,
        text=True,
        timeout=600,
        env=dict(os.environ, HF_HUB_OFFLINE="1"),
    )
    assert result.returncode == 0, result.stderr[-3000:]


def test_decoding_benchmark_measures_correct_responses(tmp_path):
    out = tmp_path / "decoding.json"
    _run("decoding.py", "--repeats=1", f"--output={out}")
    result = json.loads(out.read_text())
    # A correct point answer is <point_start> <point>xT <point_end> EOS.
    assert result["tpr"]["point"] == {str(t): t + 3 for t in (5, 10, 15, 20)}
    assert all(result["tpr"]["text"][str(t)] > t + 3 for t in (5, 10, 15, 20))
    assert set(result["latency_s"]) == {"point", "text"} and set(result["throughput"]) == {"point", "text"}
    assert set(result["throughput"]["point"]) == {"1", "2", "4", "8"}
    assert len(result["steps"]["cached_s"]) == len(result["steps"]["recomputed_s"]) == 20


def test_training_step_benchmark_pairs_both_steps(tmp_path):
    out = tmp_path / "training_step.json"
    _run("training_step.py", "--repeats=2", f"--output={out}")
    result = json.loads(out.read_text())
    assert len(result["autotraces_steps_s"]) == len(result["plain_backbone_steps_s"]) == 2
    assert result["sequence_length"] > 0 and result["autotraces_step_s"] > 0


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
