"""Trajectories per second of trained `point` and `text` checkpoints, from their own (real) generation.

    python benchmarks/trajectory_throughput.py --dataset_root=DATA/val \
        --point_checkpoint=RUNS/point/checkpoints/last/pretrained_model \
        --text_checkpoint=RUNS/text/checkpoints/last/pretrained_model

Unlike `decoding.py` nothing is forced: each checkpoint answers as it was trained to, so the tokens
(and time) per trajectory are the model's own, and the executed share says how many answers were
well formed. Per mode, horizon T and batch size: trajectories per second of `predict_trajectory` (the
preprocessor excluded), and where the time goes: vision, prefill (the prompt through the language
model) and decode (the cached steps and the loop around them).
"""

import json
import platform
import statistics
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.utils.collate import lerobot_collate_fn
from loop_timing import PartTimer

from lerobot_autotraces.cli import command, refuse
from lerobot_autotraces.eval.predictors import PolicyPredictor


@dataclass
class TrajectoryThroughputConfig:
    # Trained `point` checkpoint: a pretrained_model folder (or a Hub id in the local cache).
    point_checkpoint: str
    # Trained `text` checkpoint of the same backbone.
    text_checkpoint: str
    # LeRobotDataset root the observations come from (e.g. a validation split the checkpoints share).
    dataset_root: str
    # Horizons T asked for.
    horizons: list[int] = field(default_factory=lambda: [5, 10, 20])
    # Batch sizes; a batch holds samples spread evenly over the dataset.
    batch_sizes: list[int] = field(default_factory=lambda: [1, 8])
    # Timed repeats per (mode, T, batch), after one unmeasured warm-up; the median is reported.
    repeats: int = 3
    # Where the JSON of the results is written (after each mode, so a stopped run keeps what it measured).
    output: str = "outputs/benchmarks/trajectory_throughput.json"


def observation_batch(dataset: LeRobotDataset, size: int) -> dict:
    """`size` samples spread evenly over the dataset: observations and task only (no answer)."""
    indices = np.linspace(0, len(dataset) - 1, size).round().astype(int).tolist()
    raw = lerobot_collate_fn([dataset[i] for i in indices])
    return {k: v for k, v in raw.items() if k.startswith("observation.") or k == "task"}


def timed_prediction(predictor: PolicyPredictor, batch: dict, horizon: int) -> dict[str, float]:
    """One `predict_trajectory` at `horizon`: its seconds, by part, with the tokens and executed share."""
    policy = predictor.policy
    inputs = predictor.pre({**batch, "info": {"horizon": torch.full((len(batch["task"]),), horizon)}})
    timer = PartTimer()
    timer.wrap(policy, "_processed", "vision")
    timer.wrap(
        policy.model.backbone,
        "decode",
        "prefill",
        when=lambda *a, past_key_values=None, **k: past_key_values is None,
    )
    try:
        start = time.perf_counter()
        prediction = policy.predict_trajectory(inputs)
        total = time.perf_counter() - start
    finally:
        del policy._processed, policy.model.backbone.decode
    vision, prefill = timer.seconds["vision"], timer.seconds["prefill"]
    return {
        "total_s": total,
        "vision_s": vision,
        "prefill_s": prefill,
        "decode_s": total - vision - prefill,
        "tokens": float(prediction.num_tokens.float().mean()),
        "executed": float(prediction.executed.float().mean()),
    }


def measure(predictor: PolicyPredictor, dataset: LeRobotDataset, cfg: TrajectoryThroughputConfig) -> dict:
    results = {}
    for batch_size in cfg.batch_sizes:
        batch = observation_batch(dataset, batch_size)
        for horizon in cfg.horizons:
            print(f"{predictor.name}: batch {batch_size}, T = {horizon}", flush=True)
            timed_prediction(predictor, batch, horizon)  # warm-up
            runs = [timed_prediction(predictor, batch, horizon) for _ in range(cfg.repeats)]
            median = {key: statistics.median(run[key] for run in runs) for key in runs[0]}
            results[f"batch{batch_size}_T{horizon}"] = {
                "batch_size": batch_size,
                "horizon": horizon,
                "trajectories_per_s": batch_size / median["total_s"],
                "prefill_share": median["prefill_s"] / median["total_s"],
                "vision_share": median["vision_s"] / median["total_s"],
                **median,
                "total_s_all": [run["total_s"] for run in runs],
            }
    return results


@command("trajectory_throughput")
def main(cfg: TrajectoryThroughputConfig) -> None:
    torch.manual_seed(0)
    results: dict = {
        "machine": platform.processor() or platform.machine(),
        "threads": torch.get_num_threads(),
        "dataset_root": cfg.dataset_root,
        "modes": {},
    }
    output = Path(cfg.output)
    output.parent.mkdir(parents=True, exist_ok=True)
    meta = LeRobotDatasetMetadata("local/throughput", root=cfg.dataset_root)
    for mode, checkpoint in (("point", cfg.point_checkpoint), ("text", cfg.text_checkpoint)):
        predictor = PolicyPredictor(checkpoint)
        if predictor.config.trajectory_mode != mode:
            refuse(
                "trajectory_throughput",
                f"--{mode}_checkpoint={checkpoint} is a {predictor.config.trajectory_mode!r} checkpoint, "
                f"not {mode!r}",
            )
        deltas = predictor.observation_delta_indices or [0]
        timestamps = {
            k: [d / meta.fps for d in deltas] for k in meta.features if k.startswith("observation.")
        }
        dataset = LeRobotDataset("local/throughput", root=cfg.dataset_root, delta_timestamps=timestamps)
        results["modes"][mode] = {
            "checkpoint": checkpoint,
            "backbone": predictor.config.backbone,
            "video_frames": predictor.config.video_frames,
            "results": measure(predictor, dataset, cfg),
        }
        output.write_text(json.dumps(results, indent=2))
    for mode, entry in results["modes"].items():
        for name, row in entry["results"].items():
            print(
                f"{mode} {name}: {row['trajectories_per_s']:.2f} trajectories/s, {row['tokens']:.1f} tokens, "
                f"prefill {row['prefill_share']:.0%}, executed {row['executed']:.0%}",
                flush=True,
            )


if __name__ == "__main__":
    main()
