"""Inference-only speed options (config `inference_dtype`, `inference_int8`, `compile_decode`).

They change numerics, so they are off by default and applied by `eval()` to the policy in memory only;
checkpoints always hold the float32 training weights. BENCHMARKS.md reports each one's latency and its
change of validation L2.
"""

import torch
from torch import nn

from ..backbones.core import Backbone
from ..configuration_autotraces import AutoTracesConfig


def lossy_options(config: AutoTracesConfig) -> list[str]:
    """The options that overwrite weights (after them, the weights cannot be trained or saved)."""
    lossy = []
    if config.inference_dtype != "float32":
        lossy.append(f"inference_dtype={config.inference_dtype}")
    if config.inference_int8:
        lossy.append("inference_int8=true")
    return lossy


def convert_for_inference(backbone: Backbone, config: AutoTracesConfig, device: str) -> None:
    """Apply the configured options to the (already merged) language model and its text head."""
    if config.inference_dtype != "float32":
        dtype = getattr(torch, config.inference_dtype)
        backbone.language_model.to(dtype)
        backbone.model.lm_head.to(dtype)
    if config.inference_int8:
        if device != "cpu":
            raise ValueError("inference_int8 is PyTorch's CPU dynamic quantisation: use device=cpu.")
        torch.ao.quantization.quantize_dynamic(
            backbone.language_model.layers, {nn.Linear}, dtype=torch.qint8, inplace=True
        )
    if config.compile_decode:
        backbone.compile_cached_step()
