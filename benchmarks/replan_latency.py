"""Live re-planning latency: a recorded episode replayed through `select_action`, re-planning every step.

    python benchmarks/replan_latency.py --backbone=smollm2 --output=outputs/benchmarks/replan_latency.json

Each step sends what a robot sends (the current frame and state, batch 1) and asks for T waypoints;
`n_action_steps` = 1, so every step re-plans. Answers are forced to the well-formed
`<point_start> <point>xT <point_end> EOS` through the real heads (as in decoding.py), so an untrained
backbone costs what a trained policy that executes correctly costs. Per re-plan it reports p50 / p95 of
the whole re-plan and of its parts: preprocess (the prompt step), vision (frame processing and the
vision tower), prefill (the prompt through the language model) and decode (the cached steps with
PointHead and PointEncoder, and the rest of the call); and the process's peak resident memory.
Variants: `live` (each frame embedded once, its features kept) against `recomputed` (the whole clip
at every re-plan, as a dataset sample), each with the adapters merged into the weights
(`merge_adapters_at_inference`) and without.
"""

import json
import platform
import resource
import statistics
import tempfile
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import torch
from decoding import build, forced_logits
from lerobot.datasets import LeRobotDataset
from lerobot.utils.collate import lerobot_collate_fn
from loop_timing import PartTimer

from lerobot_autotraces.cli import command
from lerobot_autotraces.world.configuration_world import SampleDataConfig
from lerobot_autotraces.world.sample_data import write_sample_dataset

VARIANTS = {
    "live, merged": (True, True),
    "live, unmerged": (True, False),
    "recomputed, merged": (False, True),
    "recomputed, unmerged": (False, False),
}


@dataclass
class ReplanLatencyConfig:
    # Backbone of the policy (`smollm2`: the embedded default; `tiny`: the test model).
    backbone: str = "smollm2"
    # Waypoints asked for at every re-plan.
    horizon: int = 10
    # Video frames of the policy's clip.
    video_frames: int = 9
    # Re-plans measured per variant, after `warmup` unmeasured ones.
    steps: int = 20
    warmup: int = 2
    # Where the JSON of the results is written.
    output: str = "outputs/benchmarks/replan_latency.json"


def instrument(policy, horizon: int) -> PartTimer:
    """Time the parts of a re-plan, and force each answer to the well-formed one of length `horizon`."""
    ids = policy.model.token_ids
    answer = [ids.start] + [ids.point] * horizon + [ids.end, policy.model.tokenizer.eos_token_id]
    decode_tokens = policy.model.decode_tokens

    def forced(inputs, max_new_tokens, allow_points=True, logits=None):
        answers = [answer] * inputs["input_ids"].shape[0]
        return decode_tokens(inputs, len(answer), allow_points, logits=forced_logits(policy, answers))

    policy.model.decode_tokens = forced
    timer = PartTimer()
    timer.wrap(policy, "_processed", "vision")
    timer.wrap(policy.model.backbone, "frame_embeds", "vision")
    timer.wrap(
        policy.model.backbone,
        "decode",
        "prefill",
        when=lambda *a, past_key_values=None, **k: past_key_values is None,
    )
    return timer


def replay(policy, pre, frames: list[dict], timer: PartTimer, warmup: int) -> dict[str, list[float]]:
    """Seconds per re-plan, whole and by part, over the frames after the first `warmup`."""
    policy.reset()
    times: dict[str, list[float]] = defaultdict(list)
    for step, frame in enumerate(frames):
        timer.seconds.clear()
        start = time.perf_counter()
        batch = pre(dict(frame))
        preprocess = time.perf_counter() - start
        policy.select_action(batch)
        total = time.perf_counter() - start
        if step < warmup:
            continue
        times["executed"].append(float(policy.last_prediction.executed.all()))
        parts = dict(timer.seconds)
        times["total"].append(total)
        times["preprocess"].append(preprocess)
        times["vision"].append(parts.get("vision", 0.0))
        times["prefill"].append(parts.get("prefill", 0.0))
        times["decode"].append(total - preprocess - parts.get("vision", 0.0) - parts.get("prefill", 0.0))
    return times


def percentiles(values: list[float]) -> dict[str, float]:
    ordered = sorted(values)
    return {
        "p50": statistics.median(ordered),
        "p95": ordered[min(len(ordered) - 1, int(0.95 * len(ordered)))],
    }


@command("replan_latency")
def main(cfg: ReplanLatencyConfig) -> None:
    torch.manual_seed(0)
    root = Path(tempfile.mkdtemp()) / "data"
    frames_needed = cfg.warmup + cfg.steps
    write_sample_dataset(
        SampleDataConfig(output_dir=root, episodes=1, frames=frames_needed, use_videos=False)
    )
    policy, pre, clips = build(
        str(root), backbone=cfg.backbone, video_frames=cfg.video_frames, n_action_steps=1,
        inference_horizon=cfg.horizon,
    )  # fmt: skip
    current = LeRobotDataset("local/bench", root=root)
    horizon = {"info": {"horizon": torch.tensor([cfg.horizon])}}
    live_frames, clip_frames = [], []
    for index in range(frames_needed):
        live = lerobot_collate_fn([current[index]])
        live_frames.append(
            {k: live[k] for k in ("observation.images.front", "observation.state", "task")} | horizon
        )
        clip = lerobot_collate_fn([clips[index]])
        clip_frames.append(
            {k: clip[k] for k in ("observation.images.front", "observation.state", "task")} | horizon
        )
    timer = instrument(policy, cfg.horizon)
    results: dict = {
        "backbone": cfg.backbone,
        "horizon": cfg.horizon,
        "video_frames": cfg.video_frames,
        "batch_size": 1,
        "steps": cfg.steps,
        "machine": platform.processor() or platform.machine(),
        "threads": torch.get_num_threads(),
        "variants": {},
    }
    for name, (live, merged) in VARIANTS.items():
        print(f"{name}: {frames_needed} re-plans", flush=True)
        policy.train()
        policy.config.merge_adapters_at_inference = merged
        policy.eval()
        times = replay(policy, pre, live_frames if live else clip_frames, timer, cfg.warmup)
        executed = times.pop("executed")
        results["variants"][name] = {part: percentiles(values) for part, values in times.items()}
        results["variants"][name]["per_replan_s"] = times["total"]
        results["variants"][name]["executed_share"] = statistics.mean(executed)
    results["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    out = Path(cfg.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2))
    print("| variant | re-plan p50 (s) | p95 | preprocess | vision | prefill | decode |")
    print("|---|---|---|---|---|---|---|")
    for name, parts in results["variants"].items():
        cells = [f"{parts[p]['p50']:.3f}" for p in ("preprocess", "vision", "prefill", "decode")]
        print(f"| {name} | {parts['total']['p50']:.3f} | {parts['total']['p95']:.3f} | {' | '.join(cells)} |")
    print(f"peak RSS {results['peak_rss_mib']:.0f} MiB; written to {out}")


if __name__ == "__main__":
    main()
