"""Training-step cost of the point modules (BENCHMARKS.md e).

    python benchmarks/training_step.py --backbone=smollm2 --output=outputs/benchmarks/training_step.json

Times one AutoTraces training step (forward + backward: PointEncoder inputs, PointHead L1, CE) against
the plain backbone's forward + backward with the CE loss on the very same token sequence (same
length, video and LoRA), so the difference is what the point modules cost. Each is also given as
samples/s and tokens/s, with what the tokens are (video, padding, answer), and the AutoTraces step is
timed a third time with the frame-feature cache off: that step encodes every frame as the plain one does,
so it gives the point modules' overhead, and the cached one the cache's gain with a frozen tower.
"""

import json
import platform
import statistics
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from decoding import build  # noqa: E402  (same folder)
from lerobot.utils.collate import lerobot_collate_fn

from lerobot_autotraces.cli import command
from lerobot_autotraces.prompting.prompt import IGNORE_INDEX
from lerobot_autotraces.world.configuration_world import SampleDataConfig
from lerobot_autotraces.world.sample_data import write_sample_dataset


def plain_step(policy, inputs) -> None:
    """Backbone forward + backward with CE only: token embeddings, video merged, no point modules."""
    ids = inputs["input_ids"]
    embeds = policy.model.backbone.embed(ids)
    video = policy.model.backbone.video_embeds(inputs["pixel_values_videos"]).to(embeds.dtype)
    embeds = embeds.masked_scatter(
        (ids == policy.model.backbone.video_token_id)[..., None], video.reshape(-1, video.shape[-1])
    )
    mask = inputs["attention_mask"]
    hidden, _ = policy.model.backbone.decode(embeds, mask, (mask.cumsum(-1) - 1).clamp(min=0))
    labels = inputs["labels"][:, 1:]
    keep = labels != IGNORE_INDEX
    loss = F.cross_entropy(policy.model.backbone.logits(hidden[:, :-1][keep]).float(), labels[keep])
    loss.backward()


def autotraces_step(policy, batch) -> None:
    loss, _ = policy.forward(batch)
    loss.backward()


def interleaved(steps: list, repeats: int) -> list[list[float]]:
    """Seconds of each step run in turn, round after round, so load changes hit all alike."""
    for step in steps:  # warm-up (fills the frame-feature cache)
        step()
    times: list[list[float]] = [[] for _ in steps]
    for _ in range(repeats):
        for step, out in zip(steps, times, strict=True):
            start = time.perf_counter()
            step()
            out.append(time.perf_counter() - start)
    return times


def without_frame_cache(policy, step):
    """`step` with the frozen tower's frame-feature cache switched off (every frame encoded again)."""

    def run() -> None:
        cache, policy.model.frame_cache = policy.model.frame_cache, None
        try:
            step()
        finally:
            policy.model.frame_cache = cache

    return run


def token_counts(policy, inputs) -> dict[str, int]:
    """What the step's tokens are: all of them, video placeholders, left padding, supervised answer."""
    ids, mask = inputs["input_ids"], inputs["attention_mask"]
    return {
        "tokens": int(ids.numel()),
        "video_tokens": int((ids == policy.model.backbone.video_token_id).sum()),
        "padding_tokens": int((mask == 0).sum()),
        "answer_tokens": int((inputs["labels"] != IGNORE_INDEX).sum()),
    }


def rates(seconds: float, batch_size: int, tokens: int) -> dict[str, float]:
    return {"samples_per_s": batch_size / seconds, "tokens_per_s": tokens / seconds}


@dataclass
class TrainingStepConfig:
    # Backbone of the policy (`smollm2`: the embedded default; `tiny`: the test model).
    backbone: str = "smollm2"
    # Samples per training step.
    batch_size: int = 2
    # Interleaved pairs of (AutoTraces step, plain-backbone step) timed.
    repeats: int = 7
    # Where the JSON of the results is written.
    output: str = "outputs/benchmarks/training_step.json"


@command("training_step")
def main(args: TrainingStepConfig) -> None:
    torch.manual_seed(0)
    root = Path(tempfile.mkdtemp()) / "data"
    write_sample_dataset(SampleDataConfig(output_dir=root, episodes=2, frames=40, use_videos=False))
    policy, pre, dataset = build(str(root), backbone=args.backbone, train_horizon_range=(10, 10))
    policy.train()
    batch = pre(lerobot_collate_fn([dataset[i] for i in range(5, 5 + args.batch_size)]))
    inputs = policy._model_inputs(batch)
    full = lambda: (policy.zero_grad(), autotraces_step(policy, batch))  # noqa: E731
    full_s, plain_s, uncached_s = interleaved(
        [full, lambda: (policy.zero_grad(), plain_step(policy, inputs)), without_frame_cache(policy, full)],
        args.repeats,
    )
    full_median, plain_median, uncached_median = (statistics.median(t) for t in (full_s, plain_s, uncached_s))
    counts = token_counts(policy, inputs)
    # Overhead of the point modules: the step that encodes every frame, as the plain backbone's does.
    pair_overheads = [f / p - 1.0 for f, p in zip(uncached_s, plain_s, strict=True)]
    result = {
        "backbone": args.backbone,
        "machine": platform.processor() or platform.machine(),
        "threads": torch.get_num_threads(),
        "batch_size": args.batch_size,
        "sequence_length": int(inputs["input_ids"].shape[1]),
        "frozen_vision": not any(p.requires_grad for p in policy.model.backbone.vision_parameters),
        **counts,
        "autotraces_step_s": full_median,
        "autotraces": rates(full_median, args.batch_size, counts["tokens"]),
        "plain_backbone_step_s": plain_median,
        "plain_backbone": rates(plain_median, args.batch_size, counts["tokens"]),
        "autotraces_without_frame_cache_step_s": uncached_median,
        "point_module_overhead": uncached_median / plain_median - 1.0,
        "point_module_overhead_per_pair": pair_overheads,
        "frame_cache_saving": 1.0 - full_median / uncached_median,
        "autotraces_steps_s": full_s,
        "plain_backbone_steps_s": plain_s,
        "autotraces_without_frame_cache_steps_s": uncached_s,
    }
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    Path(args.output).write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
