"""Decoding benchmarks, `point` against `text` on the same backbone and tokenizer (BENCHMARKS.md a-d, g).

    python benchmarks/decoding.py --backbone=smollm2 --output=outputs/benchmarks/decoding.json

Every response is decoded as a correct one would be: the answer's tokens (those of the ground-truth
trajectory of real samples) are forced step by step through the real KV-cached loop, so an untrained
model costs exactly what a trained one that executes correctly costs. Measures (a) tokens per
response, (b) decode latency per trajectory, (c) cached step time against T and against recomputing
without the cache, (d) throughput against batch size (trajectories per second at T = 10), (g) one step
of the real loop emitting a `<point>` (PointHead, PointEncoder, feedback) against one emitting a plain
text token at the same cache length, and the 20th point's step against the 1st, in interleaved repeats.
"""

import json
import platform
import statistics
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import torch
from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.policies.factory import make_policy, make_pre_post_processors
from lerobot.utils.collate import lerobot_collate_fn
from loop_timing import spread, timed_decode_calls

from lerobot_autotraces import AutoTracesConfig
from lerobot_autotraces.cli import command
from lerobot_autotraces.geometry import compose_actions
from lerobot_autotraces.processor_autotraces import AutoTracesPromptStep
from lerobot_autotraces.prompting.batch_keys import QUESTION_PREFIX
from lerobot_autotraces.world.configuration_world import SampleDataConfig
from lerobot_autotraces.world.sample_data import write_sample_dataset

HORIZONS = (5, 10, 15, 20)
# Points of the step comparison's answer: steps 1 and STEP_POINTS are compared for flatness.
STEP_POINTS = 20


@dataclass
class DecodingConfig:
    # Backbone of the policy (`smollm2`: the embedded default; `tiny`: the test model).
    backbone: str = "smollm2"
    # Where the JSON of the results is written (after each mode, so a stopped run keeps what it measured).
    output: str = "outputs/benchmarks/decoding.json"
    # Repeats of each latency and throughput measurement; the median is reported.
    repeats: int = 3
    # Interleaved repeats of (g): a point answer, then a text answer, each decoded once per repeat.
    step_repeats: int = 15


def forced_logits(policy, answers: list[list[int]]):
    """A logits function for `generate` that runs the real head, then makes `answers` the argmax."""
    step = {"k": 0}

    def logits(hidden: torch.Tensor) -> torch.Tensor:
        out = policy.model.backbone.logits(hidden).float()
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
    longest = max(len(a) for a in answers)
    policy.model.decode_tokens(model_inputs, longest, logits=forced_logits(policy, answers))
    return time.perf_counter() - start


def step_times(policy, inputs, steps: int) -> tuple[list[float], list[float]]:
    """Per-step seconds with the KV cache, and recomputing the whole prefix each step without it."""
    model_inputs = policy._model_inputs(inputs, QUESTION_PREFIX)
    embeds = policy.model.input_embeddings(model_inputs)
    mask = model_inputs["attention_mask"]
    position = (mask.cumsum(-1) - 1).clamp(min=0)
    cached, recomputed = [], []
    with torch.no_grad():
        hidden, cache = policy.model.backbone.decode(embeds, mask, position, use_cache=True)
        step_embed = embeds[:, -1:]
        for k in range(steps):
            mask = torch.cat([mask, mask.new_ones(mask.shape[0], 1)], dim=1)
            start = time.perf_counter()
            hidden, cache = policy.model.backbone.decode(
                step_embed, mask, position[:, -1:] + k + 1, past_key_values=cache, use_cache=True
            )
            cached.append(time.perf_counter() - start)
            embeds = torch.cat([embeds, step_embed], dim=1)
            full_position = (mask.cumsum(-1) - 1).clamp(min=0)
            start = time.perf_counter()
            policy.model.backbone.decode(embeds, mask, full_position, use_cache=False)
            recomputed.append(time.perf_counter() - start)
    return cached, recomputed


def loop_step_seconds(policy, inputs, answer: list[int], allow_points: bool) -> list[float]:
    """Seconds of each whole step of the real loop: from one cached `decode` call's start to the next's.

    Step k (from 1) holds the decode of answer token k-1 and everything the loop does for token k: the
    text head, and for a `<point>` the PointHead, the PointEncoder and its feedback."""
    model_inputs = policy._model_inputs(inputs, QUESTION_PREFIX)
    with timed_decode_calls(policy) as starts:
        forced = forced_logits(policy, [answer])
        policy.model.decode_tokens(model_inputs, len(answer), allow_points, logits=forced)
    return [end - start for start, end in zip(starts[1:], starts[2:], strict=False)]


def step_comparison(policy, pre, dataset, repeats: int) -> dict:
    """(g): per repeat, a forced T = 20 point answer then a forced plain-text answer of as many tokens,
    on the same prompt (so step k has the same cache length in both); ratios are per repeat."""
    inputs, _ = prompt_and_answers(pre, dataset, [10], STEP_POINTS)
    ids = policy.model.token_ids
    eos = policy.model.tokenizer.eos_token_id
    point_answer = [ids.start] + [ids.point] * STEP_POINTS + [ids.end, eos]
    plain = policy.model.tokenizer.encode(" 1", add_special_tokens=False)[-1]
    text_answer = [plain] * (len(point_answer) - 1) + [eos]
    loop_step_seconds(policy, inputs, point_answer, True)  # warm-up
    loop_step_seconds(policy, inputs, text_answer, False)
    point_steps, text_steps = [], []
    for _ in range(repeats):
        point_steps.append(loop_step_seconds(policy, inputs, point_answer, True)[:STEP_POINTS])
        text_steps.append(loop_step_seconds(policy, inputs, text_answer, False)[:STEP_POINTS])
    point_over_text = [sum(p) / sum(t) for p, t in zip(point_steps, text_steps, strict=True)]
    last_over_first = [p[-1] / p[0] for p in point_steps]
    return {
        "point_step_ms": spread([1e3 * statistics.mean(p) for p in point_steps]),
        "text_step_ms": spread([1e3 * statistics.mean(t) for t in text_steps]),
        "point_over_text": spread(point_over_text),
        "point_step_1_ms": spread([1e3 * p[0] for p in point_steps]),
        f"point_step_{STEP_POINTS}_ms": spread([1e3 * p[-1] for p in point_steps]),
        f"step_{STEP_POINTS}_over_step_1": spread(last_over_first),
        "per_step_ms": {
            "point": [1e3 * statistics.median(k) for k in zip(*point_steps, strict=True)],
            "text": [1e3 * statistics.median(k) for k in zip(*text_steps, strict=True)],
        },
    }


def _print_spread(name: str, figure: dict[str, float]) -> None:
    print(
        f"{name}: median {figure['median']:.3f} (quartiles {figure['q1']:.3f} - {figure['q3']:.3f}, "
        f"range {figure['min']:.3f} - {figure['max']:.3f}, {figure['n']} repeats)",
        flush=True,
    )


@command("decoding")
def main(cfg: DecodingConfig) -> None:
    torch.manual_seed(0)
    root = Path(tempfile.mkdtemp()) / "data"
    write_sample_dataset(SampleDataConfig(output_dir=root, episodes=2, frames=40, use_videos=False))
    indices = [10, 11, 12, 13, 50, 51, 52, 53]
    results: dict = {
        "backbone": cfg.backbone,
        "machine": platform.processor() or platform.machine(),
        "threads": torch.get_num_threads(),
        "tpr": {},
        "latency_s": {},
        "steps": {},
        "throughput": {},
    }
    for mode in ("point", "text"):
        policy, pre, dataset = build(str(root), backbone=cfg.backbone, trajectory_mode=mode)
        policy.eval()
        for horizon in HORIZONS:
            print(f"{mode}: latency at T = {horizon}", flush=True)
            inputs, answers = prompt_and_answers(pre, dataset, indices[:1], horizon)
            _, all_answers = prompt_and_answers(pre, dataset, indices, horizon)
            results["tpr"].setdefault(mode, {})[horizon] = statistics.mean(len(a) for a in all_answers)
            decode(policy, inputs, answers)  # warm-up
            results["latency_s"].setdefault(mode, {})[horizon] = statistics.median(
                decode(policy, inputs, answers) for _ in range(cfg.repeats)
            )
        if mode == "point":
            inputs, _ = prompt_and_answers(pre, dataset, indices[:1], 20)
            cached, recomputed = step_times(policy, inputs, 20)
            results["steps"] = {"cached_s": cached, "recomputed_s": recomputed}
            print("point: one loop step against a text one (interleaved repeats)", flush=True)
            results["loop_steps"] = step_comparison(policy, pre, dataset, cfg.step_repeats)
            for name in ("point_over_text", f"step_{STEP_POINTS}_over_step_1"):
                _print_spread(name, results["loop_steps"][name])
        for batch_size in (1, 2, 4, 8):
            print(f"{mode}: throughput at batch {batch_size}", flush=True)
            inputs, answers = prompt_and_answers(pre, dataset, indices[:batch_size], 10)
            seconds = statistics.median(decode(policy, inputs, answers) for _ in range(cfg.repeats))
            results["throughput"].setdefault(mode, {})[batch_size] = batch_size / seconds
        # Written after each mode, so an interrupted run keeps what it measured.
        Path(cfg.output).parent.mkdir(parents=True, exist_ok=True)
        Path(cfg.output).write_text(json.dumps(results, indent=2))
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
