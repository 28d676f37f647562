"""The AutoTraces network: a transformers VLM with `<point>` tokens, LoRA, the PointEncoder and the PointHead.

It owns the weights and what is computed with them (embedding assembly, the stage losses, generation);
`AutoTracesPolicy` (modeling_autotraces.py) turns LeRobot batches into its inputs and keeps the live state,
as `ACTPolicy` does around `ACT`. Trajectory modes read answers back through it (`TrajectoryNetwork`).
"""

import torch
import torch.nn.functional as F
from peft import LoraConfig, get_peft_model
from torch import Tensor, nn

from ..backbones import load_backbone
from ..configuration_autotraces import AutoTracesConfig
from ..prompting.prompt import IGNORE_INDEX
from ..prompting.trajectory_modes import trajectory_mode
from .frame_features import FrameFeatureCache
from .generation import GeneratedSequences, TrajectoryPrediction, generate
from .inference_speedups import convert_for_inference, lossy_options
from .point_coordinates import PointCoordinates, before_previous_in_row, previous_in_row, waypoint_scale
from .point_modules import PointEncoder, PointHead
from .tokenization import add_trajectory_tokens, fit_embeddings_to_tokenizer

# The network's own modules: saved in every checkpoint, frozen or not (a later stage trains what one left).
OWN_MODULES = ("point_encoder.", "point_head.", "point_query", "point_coordinates.")


def _quantization_config(config: AutoTracesConfig):
    if not config.load_in_4bit:
        return None
    if not torch.cuda.is_available():
        raise ValueError("load_in_4bit (QLoRA) needs CUDA and bitsandbytes; this machine has no CUDA device.")
    from transformers import BitsAndBytesConfig

    return BitsAndBytesConfig(
        load_in_4bit=True,
        bnb_4bit_quant_type="nf4",
        bnb_4bit_use_double_quant=True,
        bnb_4bit_compute_dtype=getattr(torch, config.dtype) if config.dtype != "float32" else torch.bfloat16,
        llm_int8_skip_modules=["vision_tower", "multi_modal_projector", "lm_head"],
    )


class AutoTracesNetwork(nn.Module):
    """Backbone with LoRA, `<point>` modules and the KV-cached trajectory decoder (sections 3.1-3.4)."""

    def __init__(self, config: AutoTracesConfig, state_stats: dict | None = None):
        super().__init__()
        self.config = config
        self.trajectory_mode = trajectory_mode(config.trajectory_mode)
        backbone = load_backbone(
            config.backbone,
            dtype=getattr(torch, config.dtype),
            quantization_config=_quantization_config(config),
            attn_implementation=config.attn_implementation,
            revision=config.backbone_revision,
            trust_remote_code=config.trust_remote_code,
        )
        self.backbone = backbone
        self.tokenizer = backbone.processor.tokenizer
        self.token_ids = add_trajectory_tokens(self.tokenizer)
        self.answer_opening_waypoints = config.answer_opening_waypoints
        fit_embeddings_to_tokenizer(backbone.model, self.tokenizer)
        self.vlm = self._wrap_with_lora(backbone)
        hidden = backbone.hidden_size
        self.point_encoder = PointEncoder(
            hidden,
            config.point_encoder_hidden,
            config.point_num_frequencies,
            config.point_max_wavelength,
            config.point_min_wavelength,
            longest_answer=config.max_horizon if config.point_time_encoding else None,
        )
        self.point_head = PointHead(hidden, config.point_head_hidden, config.point_head_input_norm)
        self.point_coordinates = PointCoordinates(
            config.point_coordinates, waypoint_scale(state_stats, config.history_length)
        )
        # Input embedding of the `fixed` mode's placeholders (one learned query, UrbanGPT-style).
        self.point_query = nn.Parameter(torch.zeros(hidden))
        self._freeze_what_this_stage_never_uses()
        capacity = config.frame_feature_cache_size
        self.frame_cache = FrameFeatureCache(capacity) if capacity > 0 else None
        if config.gradient_checkpointing:
            backbone.model.gradient_checkpointing_enable(
                gradient_checkpointing_kwargs={"use_reentrant": False}
            )
            backbone.model.enable_input_require_grads()
        self.adapters_folded = False
        self._speedups_applied = False

    # ----- set-up -------------------------------------------------------------------------------

    def _wrap_with_lora(self, backbone) -> nn.Module:
        """LoRA on the language model only; new token rows and (optionally) the text head train too."""
        model = backbone.model
        model.requires_grad_(False)
        freeze_vision = self.config.freeze_vision
        if freeze_vision is None:
            freeze_vision = backbone.pretrained_vision
        new_rows = self.token_ids.as_list()
        trainable_tokens = {"embed_tokens": new_rows}
        if not self.config.train_text_head:
            trainable_tokens["lm_head"] = new_rows
        lora = LoraConfig(
            r=self.config.lora_r,
            lora_alpha=self.config.lora_alpha,
            lora_dropout=self.config.lora_dropout,
            target_modules=self.config.lora_target_modules,
            trainable_token_indices=trainable_tokens,
            modules_to_save=["lm_head"] if self.config.train_text_head else None,
        )
        if self.config.load_in_4bit:
            from peft import prepare_model_for_kbit_training

            model = prepare_model_for_kbit_training(model, use_gradient_checkpointing=False)
        wrapped = get_peft_model(model, lora)
        if not freeze_vision:
            for param in backbone.vision_parameters:
                param.requires_grad_(True)
        return wrapped

    def _freeze_what_this_stage_never_uses(self) -> None:
        """No gradient ever reaches these here: frozen, they get no optimizer state and no DDP bucket."""
        mode, stage = self.trajectory_mode, self.config.stage
        # Stage 1 feeds no answer: the PointEncoder trains there only when it also reads the context.
        feeds_context = self.config.context_waypoints == "point"
        self.point_encoder.requires_grad_(mode.feeds_points and (stage == 2 or feeds_context))
        self.point_head.requires_grad_(mode.feeds_points and stage == 2)
        self.point_query.requires_grad_(mode.uses_point_query)
        if stage == 2 and not mode.learns_answer_tokens:  # nothing for the text head to learn
            for name, param in self.vlm.named_parameters():
                if ".lm_head." in name:
                    param.requires_grad_(False)

    def train(self, mode: bool = True) -> "AutoTracesNetwork":
        """eval() folds the adapters into the weights for fast inference (and applies the inference
        speed options); train() unfolds them."""
        if mode:
            self.refuse_if_converted("train")
        super().train(mode)
        self.fold_adapters(not mode)
        if not mode and not self._speedups_applied:
            convert_for_inference(self.backbone, self.config, str(self.config.device))
            self._speedups_applied = True
        return self

    def refuse_if_converted(self, action: str) -> None:
        if self._speedups_applied and lossy_options(self.config):
            raise RuntimeError(
                f"Cannot {action} this policy: eval() converted it for inference "
                f"({', '.join(lossy_options(self.config))}), which rounds its weights. Load the checkpoint "
                "again without those options to train or save it."
            )

    def fold_adapters(self, fold: bool) -> None:
        """Merge (or unmerge) LoRA and the trainable token rows; a no-op where merging would round."""
        cfg = self.config
        foldable = cfg.merge_adapters_at_inference and cfg.dtype == "float32" and not cfg.load_in_4bit
        if fold == self.adapters_folded or (fold and not foldable):
            return
        if fold:
            self.vlm.merge_adapter()
        else:
            self.vlm.unmerge_adapter()
        self.adapters_folded = fold

    def parameter_groups(self) -> list[dict]:
        """Three groups (LoRA and vision; text head and new token rows; point modules), each at its rate."""
        cfg = self.config
        scales = {"backbone": 1.0, "text_head": cfg.optimizer_text_head_lr_scale}
        scales["point_modules"] = cfg.optimizer_point_modules_lr_scale
        groups: dict[str, list[nn.Parameter]] = {name: [] for name in scales}
        for name, param in self.named_parameters():
            if not param.requires_grad:
                continue
            if name.startswith(OWN_MODULES):
                groups["point_modules"].append(param)
            elif ".lm_head." in name or "trainable_tokens" in name:
                groups["text_head"].append(param)
            else:
                groups["backbone"].append(param)
        return [
            {"params": params, "lr": cfg.learning_rate * scales[name]}
            for name, params in groups.items()
            if params
        ]

    def weights_to_save(self) -> dict[str, Tensor]:
        """Trainable weights only, unless the backbone cannot be rebuilt identically from its name."""
        state = self.state_dict()
        if not self.backbone.weights_reproducible:
            return state
        trainable = {name for name, p in self.named_parameters() if p.requires_grad}
        if self.backbone.vision_in_checkpoint:
            vision = {id(p) for module in self.backbone.vision_modules for p in module.parameters()}
            trainable |= {name for name, p in self.named_parameters() if id(p) in vision}
        return {k: v for k, v in state.items() if k in trainable or k.startswith(OWN_MODULES)}

    @property
    def device(self) -> torch.device:
        return self.point_head.mlp[0].weight.device

    # ----- embeddings ---------------------------------------------------------------------------

    def input_embeddings(self, inputs: dict[str, Tensor]) -> Tensor:
        """Token embeddings with video features and PointEncoder(x, y) merged in at their placeholders."""
        input_ids = inputs["input_ids"]
        embeds = self.backbone.embed(input_ids)
        point_mask = inputs["point_input_mask"]
        if bool(point_mask.any()):
            # Only the `<point>` positions are encoded, not every position of the batch.
            encoded = self.point_encoder(
                self.point_coordinates.encoder_input(inputs["point_values"][point_mask]),
                inputs["point_times"][point_mask],
                inputs["point_times_known"][point_mask],
            ).to(embeds.dtype)
            embeds = embeds.masked_scatter(point_mask[..., None], encoded)
        placeholders = (input_ids == self.token_ids.point) & ~point_mask
        if self.trajectory_mode.uses_point_query and bool(placeholders.any()):
            embeds = torch.where(placeholders[..., None], self.point_query.to(embeds.dtype), embeds)
        video_mask = input_ids == self.backbone.video_token_id
        if "frame_features" in inputs:
            features = self.backbone.clip_embeds(inputs["frame_features"]).to(embeds.dtype)
        else:
            pixels = inputs["pixel_values_videos"].to(self.device, embeds.dtype)
            features = self._video_features(pixels).to(embeds.dtype)
        if features.shape[1] != int(video_mask[0].sum()):
            raise ValueError(
                f"The prompt holds {int(video_mask[0].sum())} video placeholders but the vision tower gave "
                f"{features.shape[1]} features: the preprocessor and the backbone disagree."
            )
        return embeds.masked_scatter(video_mask[..., None], features.reshape(-1, features.shape[-1]))

    def _video_features(self, pixels: Tensor) -> Tensor:
        """A frozen vision path embeds each distinct frame once (cached); a trained one every time."""
        if self.frame_cache is None or any(p.requires_grad for p in self.backbone.vision_parameters):
            return self.backbone.video_embeds(pixels)
        return self.backbone.clip_embeds(self.frame_cache.frame_features(pixels, self.backbone.frame_embeds))

    def hidden_states(self, inputs: dict[str, Tensor]) -> Tensor:
        embeds = self.input_embeddings(inputs)
        mask = inputs["attention_mask"]
        position_ids = (mask.cumsum(-1) - 1).clamp(min=0)
        hidden, _ = self.backbone.decode(embeds, mask, position_ids, past_key_values=None, use_cache=False)
        return hidden

    # ----- losses -------------------------------------------------------------------------------

    def forward(self, inputs: dict[str, Tensor]) -> tuple[Tensor, Tensor, dict]:
        """Stage 2: CE on answer tokens + L1 on waypoints (eq. 4); stage 1: CE on the rationale.

        Returns the batch's loss, each sample's and the parts as floats (`point_l2_teacher`: the
        teacher-forced waypoint error).
        """
        hidden = self.hidden_states(inputs)
        labels = inputs["labels"]
        shifted = labels[:, 1:]
        supervised = shifted != IGNORE_INDEX
        zero = hidden.sum() * 0.0
        per_sample_ce = torch.zeros(hidden.shape[0], device=hidden.device)
        if bool(supervised.any()):
            token_logits = self.backbone.logits(hidden[:, :-1][supervised]).float()
            token_ce = F.cross_entropy(token_logits, shifted[supervised], reduction="none")
            rows = supervised.nonzero()[:, 0]
            per_sample_ce = per_sample_ce.index_add(0, rows, token_ce) / supervised.sum(1).clamp(min=1)
            text_loss = token_ce.mean()
        else:
            text_loss = zero
        target_mask = inputs["target_mask"]
        per_sample_l1 = torch.zeros(hidden.shape[0], device=hidden.device)
        info = {}
        if self.config.stage == 2 and bool(target_mask.any()):
            targets = inputs["point_targets"][target_mask].float()
            rows = target_mask.nonzero()[:, 0]
            # Teacher forcing: the waypoints before each target are the ground truth's.
            predicted = self.waypoints_after(hidden[target_mask], targets, rows, inputs["previous_waypoint"])
            point_l1 = (predicted - targets).abs().sum(-1)
            per_sample_l1 = per_sample_l1.index_add(0, rows, point_l1) / target_mask.sum(1).clamp(min=1)
            point_loss = point_l1.mean()
            info["point_l2_teacher"] = float((predicted - targets).detach().norm(dim=-1).mean())
        else:
            point_loss = zero
        cfg = self.config
        loss = cfg.text_loss_weight * text_loss + cfg.point_loss_weight * point_loss
        per_sample = cfg.text_loss_weight * per_sample_ce + cfg.point_loss_weight * per_sample_l1
        info = {"text_loss": float(text_loss.detach()), "point_loss": float(point_loss.detach()), **info}
        return loss, per_sample, info

    def waypoints_after(self, hidden: Tensor, fed: Tensor, rows: Tensor, previous_waypoint: Tensor) -> Tensor:
        """The PointHead's waypoints (metres) from the states at the answer's targets, listed row by row,
        each continuing the waypoint `fed` before it; `previous_waypoint` (B, 2) is the robot's at t-1."""
        return self.point_coordinates.to_metres(
            self.point_head(hidden),
            previous_in_row(fed, rows),
            before_previous_in_row(fed, rows, previous_waypoint),
        )

    # ----- generation ---------------------------------------------------------------------------

    @property
    def max_new_tokens(self) -> int:
        if self.config.max_new_tokens is not None:
            return self.config.max_new_tokens
        return self.trajectory_mode.max_new_tokens(self.config.max_horizon)

    def _banned_tokens(self) -> list[int]:
        ids = [self.backbone.video_token_id, self.backbone.image_token_id]
        return [i for i in ids if i is not None]

    def decode_tokens(
        self, inputs: dict[str, Tensor], max_new_tokens: int, allow_points: bool = True, logits=None
    ) -> GeneratedSequences:
        """The KV-cached loop on this network's modules; `logits` replaces the text head (benchmarks)."""
        return generate(
            decode=self.backbone.decode,
            logits=logits or self.backbone.logits,
            embed=self.backbone.embed,
            point_encoder=self._encode_metres,
            point_head=self._decode_metres,
            inputs_embeds=self.input_embeddings(inputs),
            attention_mask=inputs["attention_mask"],
            horizons=inputs["horizon"],
            previous_waypoint=inputs["previous_waypoint"],
            token_ids=self.token_ids,
            eos_token_id=self.tokenizer.eos_token_id,
            banned_token_ids=self._banned_tokens(),
            max_new_tokens=max_new_tokens,
            allow_points=allow_points,
        )

    def _encode_metres(self, points: Tensor, times: Tensor, times_known: Tensor) -> Tensor:
        return self.point_encoder(self.point_coordinates.encoder_input(points), times, times_known)

    def _decode_metres(self, hidden: Tensor, previous: Tensor, before_previous: Tensor) -> Tensor:
        return self.point_coordinates.to_metres(self.point_head(hidden), previous, before_previous)

    @torch.no_grad()
    def predict_trajectory(self, inputs: dict[str, Tensor]) -> TrajectoryPrediction:
        """Greedy waypoints at each question's horizon, with execution flags."""
        return self.trajectory_mode.predict(self, inputs, inputs["horizon"].cpu())

    @torch.no_grad()
    def generate_text(self, inputs: dict[str, Tensor], max_new_tokens: int) -> list[str]:
        """Free text (no `<point>`) after each question, e.g. stage 1's rationale."""
        result = self.decode_tokens(inputs, max_new_tokens, allow_points=False)
        return [self.tokenizer.decode(t, skip_special_tokens=True).strip() for t in result.tokens]
