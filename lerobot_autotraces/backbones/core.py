"""The backbone contract: a loaded VLM plus the few entry points the policy calls, whatever its family."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from torch import nn
from transformers import DynamicCache, PreTrainedModel, ProcessorMixin
from transformers.cache_utils import Cache

SUPPORTED_FAMILIES = ("llava_next_video", "llava_onevision")


@dataclass
class Backbone:
    """A loaded VLM plus the handful of entry points the policy needs (family-independent).

    Keep `model` the bare VLM: PEFT injects LoRA in place, so these entry points see the adapters.
    """

    model: PreTrainedModel
    processor: ProcessorMixin
    pretrained_vision: bool  # vision tower + projector carry pretrained weights: the policy freezes them
    weights_reproducible: bool  # False: the name cannot rebuild the weights, checkpoints must store them all
    # The vision tower and projector were trained on this machine: checkpoints store them.
    vision_in_checkpoint: bool = False
    # The language model as the KV-cached steps call it (`compile_cached_step` swaps in a compiled one).
    cached_step_model: nn.Module | None = field(default=None, repr=False)

    @property
    def model_type(self) -> str:
        return self.model.config.model_type

    @property
    def hidden_size(self) -> int:
        return self.model.config.text_config.hidden_size

    @property
    def video_token_id(self) -> int:
        return self.model.config.video_token_id

    @property
    def image_token_id(self) -> int | None:
        return getattr(self.model.config, "image_token_id", None)

    @property
    def language_model(self) -> nn.Module:
        """The module LoRA targets (a decoder-only transformer without its head)."""
        return self.model.model.language_model

    @property
    def vision_modules(self) -> list[nn.Module]:
        """Vision tower, projector and (LLaVA-NeXT-Video) resampler: what the policy freezes or trains."""
        inner = self.model.model
        names = ("vision_tower", "multi_modal_projector", "vision_resampler")
        return [getattr(inner, name) for name in names if hasattr(inner, name)]

    @property
    def vision_parameters(self) -> list[nn.Parameter]:
        """The vision weights the LLM's input depends on, trained when the vision tower is.

        Those of `vision_modules` and OneVision's `image_newline` (it ends each clip), less the tower
        layers after `vision_feature_layer` and its pooled-output head, which shape nothing the LLM sees:
        left trainable they would get no gradient (and stall data-parallel training).
        """
        unused = {id(p) for module in self._unused_vision_modules() for p in module.parameters()}
        params = [p for module in self.vision_modules for p in module.parameters() if id(p) not in unused]
        newline = getattr(self.model.model, "image_newline", None)
        return [*params, newline] if newline is not None and self.model_type == "llava_onevision" else params

    def _unused_vision_modules(self) -> list[nn.Module]:
        tower = getattr(self.model.model, "vision_tower", None)
        vision = getattr(tower, "vision_model", tower)
        layers = getattr(getattr(vision, "encoder", None), "layers", None)
        if layers is None:
            return []
        chosen = self.model.config.vision_feature_layer
        chosen = chosen if isinstance(chosen, list | tuple) else [chosen]
        # hidden_states[k] is the output of the first k layers (k = 0: the embeddings).
        used = max(k if k >= 0 else len(layers) + 1 + k for k in chosen)
        heads = [getattr(vision, name) for name in ("post_layernorm", "head") if hasattr(vision, name)]
        return [*layers[used:], *heads]

    @property
    def tokens_per_frame(self) -> int:
        vision = self.model.config.vision_config
        side = vision.image_size // vision.patch_size
        if self.model_type == "llava_onevision":
            return math.ceil(side / 2) ** 2  # bilinear resize of the patch grid to half size, rounded up
        return (side // self.model.config.spatial_pool_stride) ** 2

    def video_tokens(self, num_frames: int) -> int:
        """How many `<video>` tokens the processor inserts (and `video_embeds` yields) for one clip."""
        newline = 1 if self.model_type == "llava_onevision" else 0  # OneVision ends a clip with image_newline
        return num_frames * self.tokens_per_frame + newline

    def expand_video_tokens(self, text: str, num_frames: int) -> str:
        """Repeat each `<video>` as the processor does, for callers that tokenize text and frames apart."""
        token = self.processor.video_token
        return text.replace(token, token * self.video_tokens(num_frames))

    def embed(self, input_ids: torch.LongTensor) -> torch.Tensor:
        return self.model.get_input_embeddings()(input_ids)

    def frame_embeds(self, pixel_values_videos: torch.Tensor) -> torch.Tensor:
        """(B, frames, C, H, W) -> (B, frames, tokens_per_frame, D): each frame projected and pooled alone.

        Frames never mix before the language model, so a live loop embeds each new frame once and
        reuses its features in every later clip that holds it (`clip_embeds`).
        """
        config = self.model.config
        batch, frames = pixel_values_videos.shape[:2]
        features = self.model.get_video_features(
            pixel_values_videos,
            vision_feature_layer=config.vision_feature_layer,
            vision_feature_select_strategy=config.vision_feature_select_strategy,
        ).pooler_output
        if self.model_type == "llava_onevision":  # (B, frames * n, D)
            return features.reshape(batch, frames, self.tokens_per_frame, -1)
        return torch.stack(features)  # per clip (frames, n, D)

    def clip_embeds(self, frame_features: torch.Tensor) -> torch.Tensor:
        """(B, frames, n, D) per-frame features -> (B, video_tokens(frames), D) in sequence order."""
        features = frame_features.flatten(1, 2)
        if self.model_type == "llava_onevision":  # OneVision ends a clip with image_newline
            newline = self.model.model.image_newline.to(features).expand(features.shape[0], 1, -1)
            features = torch.cat((features, newline), dim=1)
        return features

    def video_embeds(self, pixel_values_videos: torch.Tensor) -> torch.Tensor:
        """(B, frames, C, H, W) -> (B, video_tokens(frames), D): projected, pooled, in sequence order."""
        return self.clip_embeds(self.frame_embeds(pixel_values_videos))

    def decode(
        self,
        inputs_embeds: torch.Tensor,
        attention_mask: torch.Tensor,
        position_ids: torch.LongTensor,
        past_key_values: Cache | None = None,
        use_cache: bool = False,
    ) -> tuple[torch.Tensor, Cache | None]:
        """Run the language model alone: the policy merges video and point embeddings itself."""
        model = self.language_model
        if past_key_values is not None and self.cached_step_model is not None:
            model = self.cached_step_model
        if use_cache and past_key_values is None:
            past_key_values = DynamicCache(config=self.model.config.text_config)
        out = model(
            inputs_embeds=inputs_embeds,
            attention_mask=attention_mask,
            position_ids=position_ids,
            past_key_values=past_key_values,
            use_cache=use_cache,
        )
        return out.last_hidden_state, out.past_key_values if use_cache else None

    def compile_cached_step(self) -> None:
        """torch.compile the language model for one-token cached steps.

        Static shapes: inductor's CPU code for dynamic ones does not build (torch 2.11); each cache length
        compiles once, up to torch's recompile limit, beyond which those steps run eagerly.
        """
        self.cached_step_model = torch.compile(self.language_model, dynamic=False)

    def logits(self, hidden: torch.Tensor) -> torch.Tensor:
        return self.model.lm_head(hidden)
