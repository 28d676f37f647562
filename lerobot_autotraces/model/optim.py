"""Optimizer and scheduler presets of the paper (AdamW-8bit, cosine with 1 % warm-up)."""

import importlib.util
import logging
import math
from dataclasses import asdict, dataclass

import torch
from lerobot.optim.optimizers import OptimizerConfig
from lerobot.optim.schedulers import LRSchedulerConfig
from torch.optim import Optimizer
from torch.optim.lr_scheduler import LambdaLR

logger = logging.getLogger(__name__)


def bitsandbytes_usable() -> bool:
    """8-bit optimizers need both the bitsandbytes package and a CUDA device."""
    return torch.cuda.is_available() and importlib.util.find_spec("bitsandbytes") is not None


@OptimizerConfig.register_subclass("autotraces_adamw")
@dataclass
class AutoTracesAdamWConfig(OptimizerConfig):
    """AdamW that uses bitsandbytes' 8-bit states when it can (the paper's AdamW-8bit)."""

    lr: float = 2e-4
    betas: tuple[float, float] = (0.9, 0.999)
    eps: float = 1e-8
    weight_decay: float = 0.0
    grad_clip_norm: float = 1.0
    # Use bitsandbytes' AdamW8bit when bitsandbytes and CUDA are available; plain AdamW otherwise.
    use_8bit: bool = True

    def build(self, params) -> torch.optim.Optimizer:
        kwargs = asdict(self)
        kwargs.pop("grad_clip_norm")
        use_8bit = kwargs.pop("use_8bit")
        if use_8bit and bitsandbytes_usable():
            import bitsandbytes as bnb

            return bnb.optim.AdamW8bit(params, **kwargs)
        if use_8bit:
            logger.info("bitsandbytes or CUDA unavailable: using torch.optim.AdamW instead of AdamW8bit.")
        return torch.optim.AdamW(params, **kwargs)


@LRSchedulerConfig.register_subclass("cosine_with_warmup_ratio")
@dataclass
class CosineWithWarmupRatioSchedulerConfig(LRSchedulerConfig):
    """Linear warm-up over a fraction of the run, then cosine decay to zero (transformers' cosine)."""

    # Fraction of the training steps spent warming up (the paper: 0.01).
    warmup_ratio: float = 0.01
    # Resolved from warmup_ratio at build time; set it to pin an absolute number of steps.
    num_warmup_steps: int | None = None

    def build(self, optimizer: Optimizer, num_training_steps: int) -> LambdaLR:
        warmup = self.num_warmup_steps
        if warmup is None:
            warmup = math.ceil(self.warmup_ratio * num_training_steps)

        def lr_lambda(step: int) -> float:
            if step < warmup:
                return (step + 1) / (warmup + 1)
            progress = (step - warmup) / max(1, num_training_steps - warmup)
            return max(0.0, 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress))))

        return LambdaLR(optimizer, lr_lambda, -1)
