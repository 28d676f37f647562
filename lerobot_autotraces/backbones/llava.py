"""Assemble a LLaVA-NeXT-Video VLM around a Llama-style tokenizer and text config (for tiny and smollm2)."""

from __future__ import annotations

import torch
from transformers import (
    CLIPVisionConfig,
    LlavaNextImageProcessor,
    LlavaNextVideoConfig,
    LlavaNextVideoForConditionalGeneration,
    LlavaNextVideoProcessor,
    LlavaNextVideoVideoProcessor,
    PreTrainedConfig,
    PreTrainedTokenizerBase,
)

MEDIA_TOKENS = ("<video>", "<image>")


def build_processor(
    tokenizer: PreTrainedTokenizerBase, vision_config: CLIPVisionConfig
) -> LlavaNextVideoProcessor:
    """Add the media tokens, crop frames to the tower's square input: the video pooler wants a square grid."""
    size, patch = vision_config.image_size, vision_config.patch_size
    if (size // patch) % 2:
        # The processor inserts grid**2 // 4 tokens a frame, the 2x2 pooler yields (grid // 2)**2.
        raise ValueError(f"image_size // patch_size must be even, got {size} // {patch}")
    tokenizer.add_tokens(list(MEDIA_TOKENS), special_tokens=True)
    resize, crop, pinpoints = {"shortest_edge": size}, {"height": size, "width": size}, [[size, size]]
    return LlavaNextVideoProcessor(
        video_processor=LlavaNextVideoVideoProcessor(size=resize, crop_size=crop),
        image_processor=LlavaNextImageProcessor(size=resize, crop_size=crop, image_grid_pinpoints=pinpoints),
        tokenizer=tokenizer,
        patch_size=patch,
        vision_feature_select_strategy="default",
    )


def build_model(
    processor: LlavaNextVideoProcessor, vision_config: CLIPVisionConfig, text_config: PreTrainedConfig
) -> LlavaNextVideoForConditionalGeneration:
    """Randomly initialised, but the same weights on every call, leaving the caller's RNG untouched."""
    size = vision_config.image_size
    text_config.tie_word_embeddings = False  # the policy trains the text head apart from the input rows
    config = LlavaNextVideoConfig(
        vision_config=vision_config,
        text_config=text_config,
        video_token_index=processor.video_token_id,
        image_token_index=processor.image_token_id,
        image_grid_pinpoints=[[size, size]],
        tie_word_embeddings=False,
    )
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        return LlavaNextVideoForConditionalGeneration(config)
