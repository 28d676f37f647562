"""The GPU path, checked on one CUDA device without any download (BENCHMARKS.md "GPU check").

    python benchmarks/gpu_check.py --quick=true --output=outputs/benchmarks/gpu_check.json   # <= 5 min
    python benchmarks/gpu_check.py --output=outputs/benchmarks/gpu_check.json                # the 7B shape

A random LLaVA-NeXT-Video with the 7B dimensions (Vicuna-7B language model, CLIP ViT-L/14-336 tower;
`--quick` keeps 4 of the 32 language layers) is built on the device, saved, and loaded back through the
policy's real loading path, as a hub checkpoint would be. Then, on the sample dataset: stage-2 training
steps in bfloat16 (mixed precision, as lerobot-train's accelerate runs them), the same with the backbone
loaded in 4 bits and AdamW8bit (QLoRA; needs the `qlora` extra), and KV-cached decoding of forced,
well-formed `point` answers at T = 10 and 20 and of the `text` baseline at T = 10 (as decoding.py);
peak device memory of each phase. `--device=cpu --shape=tiny` runs the same code on a CPU, the 4-bit
phase then reported as skipped with its reason.
"""

import json
import platform
import statistics
import tempfile
import time
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path

import torch
from decoding import build, decode, prompt_and_answers
from lerobot.utils.collate import lerobot_collate_fn
from transformers import CLIPVisionConfig, LlamaConfig

from lerobot_autotraces.backbones.llava import build_model, build_processor
from lerobot_autotraces.backbones.tiny import VISION_CONFIG, tiny_tokenizer
from lerobot_autotraces.cli import command, refuse
from lerobot_autotraces.model.optim import bitsandbytes_usable
from lerobot_autotraces.world.configuration_world import SampleDataConfig
from lerobot_autotraces.world.sample_data import write_sample_dataset

# LLaVA-NeXT-Video-7B: Vicuna-7B and CLIP ViT-L/14 at 336 px (144 tokens a frame after 2x2 pooling).
SHAPES = {
    "7b": (
        dict(hidden_size=4096, intermediate_size=11008, num_hidden_layers=32, num_attention_heads=32),
        dict(hidden_size=1024, intermediate_size=4096, num_hidden_layers=24, num_attention_heads=16,
             image_size=336, patch_size=14),
    ),
    "tiny": (
        dict(hidden_size=64, intermediate_size=128, num_hidden_layers=2, num_attention_heads=4),
        VISION_CONFIG,
    ),
}  # fmt: skip
# The vocabulary of the 7B checkpoint (32064 rows); the in-process tokenizer uses the first ones.
VOCAB_ROWS = {"7b": 32064, "tiny": None}


@dataclass
class GpuCheckConfig:
    # Device the check runs on (cuda; cpu runs the same code for tests).
    device: str = "cuda"
    # Backbone dimensions: 7b (LLaVA-NeXT-Video-7B) or tiny.
    shape: str = "7b"
    # At most ~5 minutes: 4 of the language layers, fewer steps and repeats.
    quick: bool = False
    # Batch size of the training steps.
    train_batch_size: int = 4
    # Where the random backbone and the sample dataset are written (a temporary folder when unset).
    work_dir: str | None = None
    # Where the JSON of the results is written.
    output: str = "outputs/benchmarks/gpu_check.json"


def save_random_backbone(cfg: GpuCheckConfig, directory: Path) -> Path:
    """Build the random backbone on the device in bfloat16 and save it as a local checkpoint."""
    text, vision = SHAPES[cfg.shape]
    text = {**text, "num_hidden_layers": 4} if cfg.quick and cfg.shape == "7b" else text
    processor = build_processor(tiny_tokenizer(), CLIPVisionConfig(**vision))
    tokenizer = processor.tokenizer
    text_config = LlamaConfig(
        **text,
        vocab_size=VOCAB_ROWS[cfg.shape] or len(tokenizer),
        max_position_embeddings=4096,
        bos_token_id=tokenizer.bos_token_id,
        eos_token_id=tokenizer.eos_token_id,
        pad_token_id=tokenizer.pad_token_id,
    )
    default_dtype = torch.get_default_dtype()
    torch.set_default_dtype(torch.bfloat16)
    try:
        with torch.device(cfg.device):
            model = build_model(processor, CLIPVisionConfig(**vision), text_config)
    finally:
        torch.set_default_dtype(default_dtype)
    model.save_pretrained(directory)
    processor.save_pretrained(directory)
    del model
    return directory


def _peak_reset(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()


def _peak_gib(device: str) -> float | None:
    return torch.cuda.max_memory_allocated() / 2**30 if device.startswith("cuda") else None


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def training_steps(cfg: GpuCheckConfig, root: Path, backbone: Path, steps: int, **overrides) -> dict:
    """Seconds per stage-2 step (forward, backward, optimizer step) after one warm-up step."""
    _peak_reset(cfg.device)
    policy, pre, dataset = build(str(root), backbone=str(backbone), device=cfg.device, dtype="bfloat16",
                                 video_frames=9, **overrides)  # fmt: skip
    policy.train()
    optimizer = policy.config.get_optimizer_preset().build(policy.get_optim_params())
    batch = pre(lerobot_collate_fn([dataset[i] for i in range(cfg.train_batch_size)]))
    autocast = torch.autocast(cfg.device.split(":")[0], dtype=torch.bfloat16)
    times = []
    for step in range(steps + 1):
        _sync(cfg.device)
        start = time.perf_counter()
        with autocast if cfg.device.startswith("cuda") else nullcontext():
            loss, _ = policy.forward(batch)
        loss.backward()
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)
        _sync(cfg.device)
        if step:
            times.append(time.perf_counter() - start)
    result = {
        "step_s": statistics.median(times),
        "steps_s": times,
        "optimizer": type(optimizer).__name__,
        "peak_memory_gib": _peak_gib(cfg.device),
    }
    del policy, optimizer
    if cfg.device.startswith("cuda"):
        torch.cuda.empty_cache()
    return result


def decoding(cfg: GpuCheckConfig, root: Path, backbone: Path, repeats: int) -> dict:
    """Forced well-formed answers, KV-cached, at batch 1: point at T = 10 and 20, text at T = 10."""
    results = {}
    for mode, horizons in (("point", (10, 20)), ("text", (10,))):
        _peak_reset(cfg.device)
        policy, pre, dataset = build(str(root), backbone=str(backbone), device=cfg.device, dtype="bfloat16",
                                     video_frames=9, trajectory_mode=mode)  # fmt: skip
        policy.eval()
        for horizon in horizons:
            inputs, answers = prompt_and_answers(pre, dataset, [10], horizon)
            decode(policy, inputs, answers)  # warm-up
            seconds = statistics.median(decode(policy, inputs, answers) for _ in range(repeats))
            results[f"{mode}_T{horizon}"] = {
                "latency_s": seconds,
                "trajectories_per_s": 1.0 / seconds,
                "tokens_per_s": len(answers[0]) / seconds,
                "tokens": len(answers[0]),
                "peak_memory_gib": _peak_gib(cfg.device),
            }
        del policy
        if cfg.device.startswith("cuda"):
            torch.cuda.empty_cache()
    return results


@command("gpu_check")
def main(cfg: GpuCheckConfig) -> None:
    if cfg.device.startswith("cuda") and not torch.cuda.is_available():
        refuse("gpu_check", "no CUDA device here; pass --device=cpu --shape=tiny to run it on a CPU.")
    work = Path(cfg.work_dir or tempfile.mkdtemp(prefix="gpu_check_"))
    root = work / "data"
    if not root.exists():
        write_sample_dataset(SampleDataConfig(output_dir=root, episodes=2, frames=40, use_videos=False))
    print(f"building the random {cfg.shape} backbone on {cfg.device}", flush=True)
    backbone = save_random_backbone(cfg, work / f"backbone_{cfg.shape}{'_quick' if cfg.quick else ''}")
    steps, repeats = (3, 2) if cfg.quick else (10, 5)
    cpu_name = platform.processor() or platform.machine()
    device_name = torch.cuda.get_device_name() if cfg.device.startswith("cuda") else cpu_name
    results: dict = {"device": device_name, "shape": cfg.shape, "quick": cfg.quick, "video_frames": 9}
    out = Path(cfg.output)
    out.parent.mkdir(parents=True, exist_ok=True)

    print("stage-2 training steps, bfloat16", flush=True)
    results["train_bf16"] = training_steps(cfg, root, backbone, steps, optimizer_use_8bit=False)
    out.write_text(json.dumps(results, indent=2))
    print("stage-2 training steps, 4-bit backbone and AdamW8bit", flush=True)
    if bitsandbytes_usable():
        results["train_qlora"] = training_steps(cfg, root, backbone, steps, load_in_4bit=True)
    else:
        results["train_qlora"] = {"skipped": "needs CUDA and bitsandbytes (pip install '.[qlora]')"}
    out.write_text(json.dumps(results, indent=2))
    print("KV-cached decoding, batch 1", flush=True)
    results["decoding"] = decoding(cfg, root, backbone, repeats)
    out.write_text(json.dumps(results, indent=2))
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
