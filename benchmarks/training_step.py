"""Training-step cost of the point modules (BENCHMARKS.md e).

    python benchmarks/training_step.py --backbone=smollm2 --output=outputs/benchmarks/training_step.json

Times one AutoTraces training step (forward + backward: PointEncoder inputs, PointHead L1, CE) against
the plain backbone's forward + backward with the CE loss on the very same token sequence (same
length, video and LoRA), so the difference is what the point modules cost.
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


def interleaved(first, second, repeats: int) -> tuple[list[float], list[float]]:
    """Seconds of `first` and `second` run alternately, so load changes hit both alike."""
    first(), second()  # warm-up
    times: tuple[list[float], list[float]] = ([], [])
    for _ in range(repeats):
        for fn, out in ((first, times[0]), (second, times[1])):
            start = time.perf_counter()
            fn()
            out.append(time.perf_counter() - start)
    return times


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
    full_s, plain_s = interleaved(
        lambda: (policy.zero_grad(), autotraces_step(policy, batch)),
        lambda: (policy.zero_grad(), plain_step(policy, inputs)),
        args.repeats,
    )
    full, plain = statistics.median(full_s), statistics.median(plain_s)
    pair_overheads = [f / p - 1.0 for f, p in zip(full_s, plain_s, strict=True)]
    result = {
        "backbone": args.backbone,
        "machine": platform.processor() or platform.machine(),
        "threads": torch.get_num_threads(),
        "batch_size": args.batch_size,
        "sequence_length": int(inputs["input_ids"].shape[1]),
        "autotraces_step_s": full,
        "plain_backbone_step_s": plain,
        "point_module_overhead": full / plain - 1.0,
        "point_module_overhead_per_pair": pair_overheads,
        "autotraces_steps_s": full_s,
        "plain_backbone_steps_s": plain_s,
    }
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    Path(args.output).write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
