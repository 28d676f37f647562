"""Load the VLM backbone by name: "tiny" (unit tests), "smollm2" (offline default; "smollm2-scratch" with a
random vision tower), hub id or directory."""

from __future__ import annotations

import torch
from transformers import ProcessorMixin

from .core import SUPPORTED_FAMILIES, Backbone
from .hub import check_family, hub_model, hub_processor
from .smollm2 import ensure_cache, ensure_world_vision, smollm2_processor
from .tiny import tiny_model, tiny_processor

__all__ = ["SMOLLM2_BACKBONES", "SUPPORTED_FAMILIES", "Backbone", "load_backbone", "load_processor"]

# The embedded default with its world-pretrained, frozen vision tower, and with the random one.
SMOLLM2_BACKBONES = ("smollm2", "smollm2-scratch")


def load_processor(
    name: str, *, local_files_only: bool = False, revision: str | None = None
) -> ProcessorMixin:
    """Tokenizer and video processor, no weights: the same token ids as `load_backbone(name).processor`."""
    if name == "tiny":
        return tiny_processor()
    if name in SMOLLM2_BACKBONES:
        return smollm2_processor()
    check_family(name, revision=revision, local_files_only=local_files_only, trust_remote_code=False)
    return hub_processor(name, revision=revision, local_files_only=local_files_only)


def load_backbone(
    name: str,
    *,
    dtype: torch.dtype = torch.float32,
    quantization_config=None,
    attn_implementation: str | None = None,
    revision: str | None = None,
    local_files_only: bool = False,
    trust_remote_code: bool = False,
) -> Backbone:
    """`revision`, `local_files_only` and `trust_remote_code` only matter for hub ids and directories."""
    if name == "tiny":
        if quantization_config is not None:
            raise ValueError("The 'tiny' backbone is random, built in memory: there is nothing to quantize.")
        processor = tiny_processor()
        model = tiny_model(processor).to(dtype).eval()  # eval() like from_pretrained
        if attn_implementation is not None:
            model.set_attn_implementation(attn_implementation)
        return Backbone(model, processor, pretrained_vision=False, weights_reproducible=False)

    if name in SMOLLM2_BACKBONES:
        path, pretrained_vision = str(ensure_cache()), name == "smollm2"
        revision, local_files_only, trust_remote_code = None, True, False
    else:
        check_family(
            name, revision=revision, local_files_only=local_files_only, trust_remote_code=trust_remote_code
        )
        path, pretrained_vision = name, True
    model = hub_model(
        path,
        dtype=dtype,
        quantization_config=quantization_config,
        attn_implementation=attn_implementation,
        revision=revision,
        local_files_only=local_files_only,
        trust_remote_code=trust_remote_code,
    )
    processor = hub_processor(
        path, revision=revision, local_files_only=local_files_only, trust_remote_code=trust_remote_code
    )
    backbone = Backbone(model, processor, pretrained_vision=pretrained_vision, weights_reproducible=True)
    if name == "smollm2":
        ensure_world_vision(backbone)
        # Pretrained here, not downloaded: checkpoints carry the tower (another cache may differ).
        backbone.vision_in_checkpoint = True
    return backbone
