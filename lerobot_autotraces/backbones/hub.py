"""Any other name: a hub id or local directory holding a supported transformers VLM."""

from __future__ import annotations

import os

import torch
from transformers import (
    AutoConfig,
    AutoModelForImageTextToText,
    AutoProcessor,
    PreTrainedModel,
    ProcessorMixin,
)

from .core import SUPPORTED_FAMILIES

# Families that cannot take the policy's inputs_embeds alone, and why: said up front instead of failing late.
WHY_UNSUPPORTED = {
    "qwen2_vl": "Qwen2-VL needs input_ids together with inputs_embeds for its 3-D rotary positions",
    "qwen2_5_vl": "Qwen2.5-VL needs input_ids together with inputs_embeds for its 3-D rotary positions",
}


def check_family(name: str, *, revision: str | None, local_files_only: bool, trust_remote_code: bool) -> None:
    """Read only config.json, so an unsupported backbone fails before any weight is downloaded."""
    try:
        config = AutoConfig.from_pretrained(
            name, revision=revision, local_files_only=local_files_only, trust_remote_code=trust_remote_code
        )
    except OSError as err:
        offline = local_files_only or os.environ.get("HF_HUB_OFFLINE", "0").lower() in ("1", "true", "yes")
        where = "the local Hub cache (offline)" if offline else "the Hub"
        raise ValueError(
            f"autotraces: unknown backbone {name!r}: it is not 'tiny', 'smollm2', a local directory with a "
            f"config.json, nor a model in {where} ({err.__class__.__name__})."
        ) from err
    except ValueError as err:
        if trust_remote_code or "trust_remote_code" not in str(err):
            raise
        raise PermissionError(
            f"autotraces: backbone {name!r} ships its own modelling code, which AutoTraces does not run "
            "unless you pass --policy.trust_remote_code=true (autotraces-eval: --trust_remote_code=true)."
        ) from err
    if config.model_type not in SUPPORTED_FAMILIES:
        reason = WHY_UNSUPPORTED.get(config.model_type, "its video features are not wired into AutoTraces")
        raise ValueError(
            f"Backbone {name!r} is a {config.model_type!r} model ({reason}); "
            f"supported model types: {', '.join(SUPPORTED_FAMILIES)}."
        )


def hub_processor(
    name: str, *, revision: str | None, local_files_only: bool, trust_remote_code: bool = False
) -> ProcessorMixin:
    return AutoProcessor.from_pretrained(
        name, revision=revision, local_files_only=local_files_only, trust_remote_code=trust_remote_code
    )


def hub_model(
    name: str,
    *,
    dtype: torch.dtype,
    quantization_config,
    attn_implementation: str | None,
    revision: str | None,
    local_files_only: bool,
    trust_remote_code: bool,
) -> PreTrainedModel:
    return AutoModelForImageTextToText.from_pretrained(
        name,
        dtype=dtype,
        quantization_config=quantization_config,
        attn_implementation=attn_implementation,
        revision=revision,
        local_files_only=local_files_only,
        trust_remote_code=trust_remote_code,
    )
