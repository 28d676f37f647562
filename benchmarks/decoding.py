"""Decoding benchmarks, `point` against `text` on the same backbone and tokenizer (BENCHMARKS.md a-d).

    python benchmarks/decoding.py --backbone=smollm2 --output=outputs/benchmarks/decoding.json

Every response is decoded as a correct one would be: the answer's tokens (those of the ground-truth
trajectory of real samples) are forced step by step through the real KV-cached loop, so an untrained
model costs exactly what a trained one that executes correctly costs. Measures (a) tokens per
response, (b) decode latency per trajectory, (c) cached step time against T and against recomputing
without the cache, (d) throughput against batch size (trajectories per second at T = 10).
"""

import argparse
import json
import platform
import statistics
import tempfile
import time
from pathlib import Path

import torch
from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.policies.factory import make_policy, make_pre_post_processors
from lerobot.utils.collate import lerobot_collate_fn

from lerobot_autotraces import AutoTracesConfig
from lerobot_autotraces.batch_keys import QUESTION_PREFIX
from lerobot_autotraces.geometry import compose_actions
from lerobot_autotraces.processor_autotraces import AutoTracesPromptStep
from lerobot_autotraces.sample_data import SampleDataConfig, write_sample_dataset

HORIZONS = (5, 10, 15, 20)


def forced_logits(policy, answers: list[list[int]]):
    """A logits function for `generate` that runs the real head, then makes `answers` the argmax."""
    step = {"k": 0}

    def logits(hidden: torch.Tensor) -> torch.Tensor:
        out = policy.backbone.logits(hidden).float()
        forced = torch.full_like(out, -1e9)
        for i, answer in enumerate(answers):
            forced[i, answer[min(step["k"], len(answer) - 1)]] = 0.0
        step["k"] += 1
        return forced

    return logits


def prompt_and_answers(pre, dataset, indices: list[int], horizon: int):
    """Inference inputs for `indices` at `horizon`, and the token ids of their correct answers."""
    raw = lerobot_collate_fn([dataset[i] for i in indices])
    observation = {k: v for k, v in raw.items() if k.startswith("observation.") or k == "task"}
    inputs = pre({**observation, "info": {"horizon": torch.full((len(indices),), horizon)}})
    builder = next(step for step in pre.steps if isinstance(step, AutoTracesPromptStep)).builder
    futures = compose_actions(raw["action"].float())[..., :horizon, :2]
    answers = []
    for future in futures:
        encoded = builder.encode(torch.zeros(8, 2), torch.zeros(2), "", horizon, future=future)
        answers.append(
            [t for t, label in zip(encoded.input_ids, encoded.labels, strict=True) if label != -100]
        )
    return inputs, answers


def build(root: str, **overrides):
    """Policy, preprocessor and dataset exactly as lerobot-train makes them."""
    cfg = AutoTracesConfig(**{"device": "cpu", "push_to_hub": False, **overrides})
    meta = LeRobotDatasetMetadata("local/bench", root=root)
    policy = make_policy(cfg, ds_meta=meta)
    pre, _ = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    dataset = LeRobotDataset("local/bench", root=root, delta_timestamps=resolve_delta_timestamps(cfg, meta))
    return policy, pre, dataset


def decode(policy, inputs, answers) -> float:
    """Seconds for one batched, KV-cached decoding of exactly the answers' tokens."""
    model_inputs = policy._model_inputs(inputs, QUESTION_PREFIX)
    start = time.perf_counter()
    policy.decode_tokens(model_inputs, max(len(a) for a in answers), logits=forced_logits(policy, answers))
    return time.perf_counter() - start


def step_times(policy, inputs, steps: int) -> tuple[list[float], list[float]]:
    """Per-step seconds with the KV cache, and recomputing the whole prefix each step without it."""
    model_inputs = policy._model_inputs(inputs, QUESTION_PREFIX)
    embeds = policy.input_embeddings(model_inputs)
    mask = model_inputs["attention_mask"]
    position = (mask.cumsum(-1) - 1).clamp(min=0)
    cached, recomputed = [], []
    with torch.no_grad():
        hidden, cache = policy.backbone.decode(embeds, mask, position, use_cache=True)
        step_embed = embeds[:, -1:]
        for k in range(steps):
            mask = torch.cat([mask, mask.new_ones(mask.shape[0], 1)], dim=1)
            start = time.perf_counter()
            hidden, cache = policy.backbone.decode(
                step_embed, mask, position[:, -1:] + k + 1, past_key_values=cache, use_cache=True
            )
            cached.append(time.perf_counter() - start)
            embeds = torch.cat([embeds, step_embed], dim=1)
            full_position = (mask.cumsum(-1) - 1).clamp(min=0)
            start = time.perf_counter()
            policy.backbone.decode(embeds, mask, full_position, use_cache=False)
            recomputed.append(time.perf_counter() - start)
    return cached, recomputed


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--backbone", default="smollm2")
    parser.add_argument("--output", default="outputs/benchmarks/decoding.json")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.manual_seed(0)
    root = Path(tempfile.mkdtemp()) / "data"
    write_sample_dataset(SampleDataConfig(output_dir=root, episodes=2, frames=40, use_videos=False))
    indices = [10, 11, 12, 13, 50, 51, 52, 53]
    results: dict = {
        "backbone": args.backbone,
        "machine": platform.processor() or platform.machine(),
        "threads": torch.get_num_threads(),
        "tpr": {},
        "latency_s": {},
        "steps": {},
        "throughput": {},
    }
    for mode in ("point", "text"):
        policy, pre, dataset = build(str(root), backbone=args.backbone, trajectory_mode=mode)
        policy.eval()
        for horizon in HORIZONS:
            print(f"{mode}: latency at T = {horizon}", flush=True)
            inputs, answers = prompt_and_answers(pre, dataset, indices[:1], horizon)
            _, all_answers = prompt_and_answers(pre, dataset, indices, horizon)
            results["tpr"].setdefault(mode, {})[horizon] = statistics.mean(len(a) for a in all_answers)
            decode(policy, inputs, answers)  # warm-up
            results["latency_s"].setdefault(mode, {})[horizon] = statistics.median(
                decode(policy, inputs, answers) for _ in range(args.repeats)
            )
        if mode == "point":
            inputs, _ = prompt_and_answers(pre, dataset, indices[:1], 20)
            cached, recomputed = step_times(policy, inputs, 20)
            results["steps"] = {"cached_s": cached, "recomputed_s": recomputed}
        for batch_size in (1, 2, 4, 8):
            print(f"{mode}: throughput at batch {batch_size}", flush=True)
            inputs, answers = prompt_and_answers(pre, dataset, indices[:batch_size], 10)
            seconds = statistics.median(decode(policy, inputs, answers) for _ in range(args.repeats))
            results["throughput"].setdefault(mode, {})[batch_size] = batch_size / seconds
        # Written after each mode, so an interrupted run keeps what it measured.
        Path(args.output).parent.mkdir(parents=True, exist_ok=True)
        Path(args.output).write_text(json.dumps(results, indent=2))
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
