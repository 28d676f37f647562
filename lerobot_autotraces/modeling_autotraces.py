"""AutoTraces policy: a transformers VLM with `<point>` tokens, LoRA, PointEncoder and PointHead."""

import logging
from collections import deque
from pathlib import Path

import torch
import torch.nn.functional as F
from huggingface_hub import ModelCard
from lerobot.policies.pretrained import PreTrainedPolicy
from peft import LoraConfig, get_peft_model
from safetensors.torch import save_file
from torch import Tensor, nn

from .backbones import load_backbone
from .batch_keys import (
    INDEX_KEY,
    QUESTION_PREFIX,
    RATIONALE_PREFIX,
    RATIONALE_QUESTION_PREFIX,
    RATIONALE_SOURCE_KEY,
    TRAJECTORY_PREFIX,
)
from .checkpoint_files import (
    checkpoint_file,
    load_weights,
    read_checkpoint_config,
    refuse_checkpoint_remote_code,
)
from .configuration_autotraces import (
    MODULE_SETTINGS,
    SETTING_RANGES,
    AutoTracesConfig,
    apply_dataset_metadata,
)
from .dataset_contract import STATE_KEY
from .frame_buffer import FrameBuffer
from .frame_features import FrameFeatureCache, mean_colour_frames
from .generation import GeneratedSequences, TrajectoryPrediction, generate
from .geometry import waypoints_to_actions
from .inference_speedups import convert_for_inference, lossy_options
from .model_card import autotraces_model_card
from .point_coordinates import PointCoordinates, previous_in_row, waypoint_scale
from .point_modules import PointEncoder, PointHead
from .prompt import IGNORE_INDEX
from .prompt_settings import check_prompt_settings
from .setting_ranges import check_ranges
from .tokenization import add_trajectory_tokens, fit_embeddings_to_tokenizer
from .trajectory_modes import trajectory_mode

logger = logging.getLogger(__name__)

WEIGHTS_FILE = "model.safetensors"
# Vision features of the live clip (B, frames, n, D), kept frame by frame since `reset()`.
LIVE_FRAME_FEATURES_KEY = "autotraces.live_frame_features"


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


class AutoTracesPolicy(PreTrainedPolicy):
    """Autoregressive vision-language-trajectory policy (AutoTraces, sections 3.1-3.4)."""

    config_class = AutoTracesConfig
    name = "autotraces"

    def __init__(
        self,
        config: AutoTracesConfig,
        dataset_stats=None,
        dataset_meta=None,
        start_from_init_checkpoint: bool = True,
        **kwargs,
    ):
        super().__init__(config)
        config.validate_features()
        apply_dataset_metadata(config, dataset_meta)
        root = getattr(dataset_meta, "root", None)
        # The dataset this policy is built to train on: stage-1 rationales must come from it.
        self._training_root = None if root is None else Path(root).resolve()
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
        # The opt-in covers this load only: it is never written into config.json or train_config.json.
        config.trust_remote_code = False
        self.backbone = backbone
        self.tokenizer = backbone.processor.tokenizer
        self.token_ids = add_trajectory_tokens(self.tokenizer)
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
        self.point_head = PointHead(hidden, config.point_head_hidden)
        state_stats = (dataset_stats or {}).get(STATE_KEY)
        self.point_coordinates = PointCoordinates(
            config.point_coordinates, waypoint_scale(state_stats, config.history_length)
        )
        # Input embedding of the `fixed` mode's placeholders (one learned query, UrbanGPT-style).
        self.point_query = nn.Parameter(torch.zeros(hidden))
        self._freeze_what_this_stage_never_uses()
        self._frames = FrameBuffer(config.video_frames, config.video_frame_stride)
        capacity = config.frame_feature_cache_size
        self._frame_cache = FrameFeatureCache(capacity) if capacity > 0 else None
        if config.gradient_checkpointing:
            backbone.model.gradient_checkpointing_enable(
                gradient_checkpointing_kwargs={"use_reentrant": False}
            )
            backbone.model.enable_input_require_grads()
        self._adapters_folded = False
        self._speedups_applied = False
        self._training_steps = 0
        if config.init_checkpoint and start_from_init_checkpoint:
            self._start_from(config.init_checkpoint)
        self.reset()

    def train(self, mode: bool = True) -> "AutoTracesPolicy":
        """eval() folds the adapters into the weights for fast inference (and applies the inference
        speed options); train() unfolds them."""
        if mode:
            self._refuse_if_converted("train")
        super().train(mode)
        self._fold_adapters(not mode)
        if not mode and not self._speedups_applied:
            convert_for_inference(self.backbone, self.config, str(self.config.device))
            self._speedups_applied = True
        return self

    def _refuse_if_converted(self, action: str) -> None:
        if self._speedups_applied and lossy_options(self.config):
            raise RuntimeError(
                f"Cannot {action} this policy: eval() converted it for inference "
                f"({', '.join(lossy_options(self.config))}), which rounds its weights. Load the checkpoint "
                "again without those options to train or save it."
            )

    def _fold_adapters(self, fold: bool) -> None:
        """Merge (or unmerge) LoRA and the trainable token rows; a no-op where merging would round."""
        cfg = self.config
        foldable = cfg.merge_adapters_at_inference and cfg.dtype == "float32" and not cfg.load_in_4bit
        if fold == self._adapters_folded or (fold and not foldable):
            return
        if fold:
            self.vlm.merge_adapter()
        else:
            self.vlm.unmerge_adapter()
        self._adapters_folded = fold

    def _start_from(self, checkpoint: str) -> None:
        """Another checkpoint's weights (e.g. stage 1's) start this run; they must fit the same modules."""
        file, saved = read_checkpoint_config(checkpoint)
        differ = [
            f"{key}={saved.get(key)!r} (this run: {getattr(self.config, key)!r})"
            for key in MODULE_SETTINGS
            if saved.get(key) != getattr(self.config, key)
        ]
        if differ:
            raise ValueError(
                f"init_checkpoint {checkpoint!r} was trained with other modules: {', '.join(differ)} "
                f"(from {file}). Pass the same settings, or train without init_checkpoint."
            )
        self._load_as_safetensor(self, str(checkpoint_file(checkpoint, WEIGHTS_FILE)), "cpu", strict=False)
        logger.info("The run starts from the weights of %s.", checkpoint)

    def _freeze_what_this_stage_never_uses(self) -> None:
        """No gradient ever reaches these here: frozen, they get no optimizer state and no DDP bucket."""
        mode, stage = self.trajectory_mode, self.config.stage
        self.point_encoder.requires_grad_(mode.feeds_points)
        self.point_head.requires_grad_(mode.feeds_points and stage == 2)
        self.point_query.requires_grad_(mode.uses_point_query)
        if stage == 2 and not mode.learns_answer_tokens:  # nothing for the text head to learn
            for name, param in self.vlm.named_parameters():
                if ".lm_head." in name:
                    param.requires_grad_(False)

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

    # ----- inputs -------------------------------------------------------------------------------

    def _model_inputs(self, batch: dict, prefix: str = TRAJECTORY_PREFIX) -> dict[str, Tensor]:
        check_prompt_settings(batch, self.config)
        inputs = {k[len(prefix) :]: v for k, v in batch.items() if k.startswith(prefix)}
        if "input_ids" not in inputs:
            if prefix == TRAJECTORY_PREFIX and QUESTION_PREFIX + "input_ids" in batch:
                raise KeyError("Training needs the batch's `action` chunk: this one carries none.")
            raise KeyError(
                f"The batch has no '{prefix}*' prompt: run it through the policy's preprocessor "
                "(make_pre_post_processors / policy_preprocessor.json) first."
            )
        if LIVE_FRAME_FEATURES_KEY in batch:
            inputs["frame_features"] = batch[LIVE_FRAME_FEATURES_KEY]
        else:
            inputs["pixel_values_videos"] = self._pixel_values(batch[self.config.video_key])
        return inputs

    def _pixel_values(self, video: Tensor) -> Tensor:
        """(B, F, C, H, W) frames in [0, 1] -> the backbone's `pixel_values_videos`."""
        frames = self.config.video_frames
        if video.dim() != 5 or video.shape[1] != frames:
            raise ValueError(
                f"'{self.config.video_key}' has shape {tuple(video.shape)}, not (B, {frames}, C, H, W)"
                ": train on the dataset's delta frames, or send live frames (B, C, H, W) through "
                "select_action / predict_action_chunk, which keep the past ones."
            )
        return self._processed(video)

    def _processed(self, video: Tensor) -> Tensor:
        """The backbone's video processor on (B, F, C, H, W) frames in [0, 1] (each frame resized alone)."""
        clips = list(video.clamp(0, 1).mul(255).round().to(torch.uint8).cpu())
        processor = self.backbone.processor.video_processor
        return processor(videos=clips, return_tensors="pt")["pixel_values_videos"]

    def _with_clip(self, batch: dict) -> dict:
        """A live batch's frame is embedded once; the features of the clip ending at it join the batch.

        The buffer keeps each past frame's vision features, not its pixels, so no re-plan runs the vision
        tower on a frame it has seen.
        """
        video = batch[self.config.video_key]
        if video.dim() != 4 or LIVE_FRAME_FEATURES_KEY in batch:
            return batch
        with torch.no_grad():
            pixels = self._processed(video[:, None]).to(self.device, getattr(torch, self.config.dtype))
            features = self.backbone.frame_embeds(pixels)[:, 0]
        return {**batch, LIVE_FRAME_FEATURES_KEY: self._frames.push(features)}

    def _rationale_inputs(self, batch: dict) -> dict[str, Tensor]:
        """Stage-1 inputs; a sample without rationale is an error unless skip_missing_rationale."""
        if RATIONALE_PREFIX + "input_ids" not in batch:
            raise ValueError(
                "Stage 1 trains on chain-of-thought rationales, and this batch has none: the dataset has no "
                f"'{self.config.rationale_style}' rows in its language columns. Annotate it first "
                "(autotraces-annotate)."
            )
        source = batch.get(RATIONALE_SOURCE_KEY)
        if source is not None and self._training_root is not None and Path(source) != self._training_root:
            raise ValueError(
                f"This batch's rationales were read from {source}, but the policy trains on "
                f"{self._training_root}: its preprocessor came with a checkpoint made on another dataset. "
                "Start the run with --policy.type=autotraces --policy.init_checkpoint=CHECKPOINT (it builds "
                "a preprocessor for this dataset) instead of --policy.path=CHECKPOINT."
            )
        inputs = self._model_inputs(batch, RATIONALE_PREFIX)
        missing = ~inputs["present"].bool()
        if bool(missing.any()) and not self.config.skip_missing_rationale:
            index = batch.get(INDEX_KEY)
            which = index[missing.to(index.device)].tolist() if index is not None else "?"
            raise ValueError(
                f"Stage 1 needs a '{self.config.rationale_style}' rationale for every sample; dataset frames "
                f"{which} have none. Annotate them or set --policy.skip_missing_rationale=true."
            )
        return inputs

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
        if self._frame_cache is None or any(p.requires_grad for p in self.backbone.vision_parameters):
            return self.backbone.video_embeds(pixels)
        return self.backbone.clip_embeds(self._frame_cache.frame_features(pixels, self.backbone.frame_embeds))

    @property
    def device(self) -> torch.device:
        return self.point_head.mlp[0].weight.device

    def hidden_states(self, inputs: dict[str, Tensor]) -> Tensor:
        embeds = self.input_embeddings(inputs)
        mask = inputs["attention_mask"]
        position_ids = (mask.cumsum(-1) - 1).clamp(min=0)
        hidden, _ = self.backbone.decode(embeds, mask, position_ids, past_key_values=None, use_cache=False)
        return hidden

    # ----- training -----------------------------------------------------------------------------

    def forward(self, batch: dict, reduction: str = "mean") -> tuple[Tensor, dict]:
        """Stage 2: CE on answer tokens + L1 on waypoints (eq. 4); stage 1: CE on the rationale."""
        if self.config.stage == 1:
            inputs = self._rationale_inputs(batch)
        elif self.training:
            inputs = self._perturbed_fed_points(self._model_inputs(self._with_camera_dropout(batch)))
        else:
            inputs = self._model_inputs(batch)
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
        if self.config.stage == 2 and bool(target_mask.any()):
            targets = inputs["point_targets"][target_mask].float()
            rows = target_mask.nonzero()[:, 0]
            # Teacher forcing: the waypoint before each target is the ground truth's.
            predicted = self.point_coordinates.to_metres(
                self.point_head(hidden[target_mask]), previous_in_row(targets, rows)
            )
            point_l1 = (predicted - targets).abs().sum(-1)
            per_sample_l1 = per_sample_l1.index_add(0, rows, point_l1) / target_mask.sum(1).clamp(min=1)
            point_loss = point_l1.mean()
            teacher_l2 = float((predicted - targets).detach().norm(dim=-1).mean())
        else:
            point_loss = zero
            teacher_l2 = None
        cfg = self.config
        loss = cfg.text_loss_weight * text_loss + cfg.point_loss_weight * point_loss
        info = {"text_loss": float(text_loss.detach()), "point_loss": float(point_loss.detach())}
        if teacher_l2 is not None:
            info["point_l2_teacher"] = teacher_l2
        if teacher_l2 is not None and self._logs_free_running_now():
            info["point_l2_free"] = self._free_running_l2(batch, inputs)
        if not bool(torch.isfinite(loss.detach())):
            frames = batch.get(INDEX_KEY)
            raise FloatingPointError(
                f"The loss is non-finite (text {info['text_loss']:.4g}, point {info['point_loss']:.4g}) on "
                f"dataset frames {frames.tolist() if frames is not None else '?'} with finite inputs: the "
                "weights or the learning rate diverged. Stopped before the optimizer applies it; lower "
                "--policy.optimizer_lr or resume from an earlier checkpoint."
            )
        if reduction == "none":
            return cfg.text_loss_weight * per_sample_ce + cfg.point_loss_weight * per_sample_l1, info
        return loss, info

    def _logs_free_running_now(self) -> bool:
        """Every `free_running_log_every` stage-2 training steps (the first included)."""
        every = self.config.free_running_log_every
        if not (self.training and self.config.stage == 2 and every > 0):
            return False
        self._training_steps += 1
        return (self._training_steps - 1) % every == 0

    @torch.no_grad()
    def _free_running_l2(self, batch: dict, inputs: dict[str, Tensor]) -> float:
        """Mean waypoint error of greedy decoding on the batch's questions against its answers' targets.

        Teacher-forced error says how well the model continues exact points; this is what inference
        gets, so settings are chosen on it. Dropout is off for the decode and the adapters stay unfolded.
        """
        nn.Module.train(self, False)
        try:
            prediction = self.predict_trajectory(batch)
        finally:
            nn.Module.train(self, True)
        target_mask = inputs["target_mask"]
        errors = []
        for row in range(target_mask.shape[0]):
            targets = inputs["point_targets"][row][target_mask[row]].float().cpu()
            count = min(len(targets), int(prediction.horizons[row]))
            if count:
                errors.append((prediction.waypoints[row, :count] - targets[:count]).norm(dim=-1).mean())
        return float(torch.stack(errors).mean()) if errors else float("nan")

    def _perturbed_fed_points(self, inputs: dict[str, Tensor]) -> dict[str, Tensor]:
        """Training-time noise on the fed answer points and dropout of the history (targets stay exact).

        Under plain teacher forcing each answer point is predicted from the exact previous one, so the model
        learns to continue it and ignores the context; at inference nothing exact is fed and the first
        point falls back to the mean path (exposure bias).
        """
        cfg = self.config
        if cfg.fed_point_noise_m <= 0 and cfg.history_dropout <= 0:
            return inputs
        fed = inputs["point_input_mask"]
        values = inputs["point_values"].clone()
        answer = fed & inputs["point_times_known"][..., 1]
        if cfg.fed_point_noise_m > 0:
            noise = torch.randn_like(values) * cfg.fed_point_noise_m
            values = torch.where(answer[..., None], values + noise, values)
        if cfg.history_dropout > 0:
            history = fed & inputs["point_times_known"][..., 0] & ~inputs["point_times_known"][..., 1]
            dropped = torch.rand(values.shape[0], 1, device=values.device) < cfg.history_dropout
            values = torch.where((history & dropped)[..., None], torch.zeros_like(values), values)
        return {**inputs, "point_values": values}

    def _with_camera_dropout(self, batch: dict) -> dict:
        """Training-time camera dropout: some samples see every frame as its own mean colour.

        With few recordings the frames identify the drive and the model recalls its path instead of reading
        the history and the goal; a sample without the scene must be answered from them.
        """
        rate = self.config.camera_dropout
        video = batch.get(self.config.video_key)
        if rate <= 0 or video is None:
            return batch
        dropped = torch.rand(video.shape[0], device=video.device) < rate
        if not bool(dropped.any()):
            return batch
        shape = (-1,) + (1,) * (video.dim() - 1)
        withheld = torch.where(dropped.view(shape), mean_colour_frames(video), video)
        return {**batch, self.config.video_key: withheld}

    def wrap_with_peft(self, peft_config=None, peft_cli_overrides: dict | None = None):
        """AutoTraces applies LoRA itself (language model, new token rows, heads): say where to set it."""
        raise ValueError(
            "AutoTraces already trains LoRA adapters on its language model; drop the --peft.* options and "
            "use --policy.lora_r, --policy.lora_alpha, --policy.lora_dropout, --policy.lora_target_modules."
        )

    def get_optim_params(self) -> list[dict]:
        """Three groups (LoRA and vision; text head and new token rows; point modules), each at its rate."""
        cfg = self.config
        scales = {"backbone": 1.0, "text_head": cfg.optimizer_text_head_lr_scale}
        scales["point_modules"] = cfg.optimizer_point_modules_lr_scale
        groups: dict[str, list[nn.Parameter]] = {name: [] for name in scales}
        for name, param in self.named_parameters():
            if not param.requires_grad:
                continue
            if name.startswith(("point_encoder.", "point_head.", "point_query")):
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

    # ----- inference ----------------------------------------------------------------------------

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
        """The KV-cached loop on this policy's modules; `logits` replaces the text head (benchmarks)."""
        return generate(
            decode=self.backbone.decode,
            logits=logits or self.backbone.logits,
            embed=self.backbone.embed,
            point_encoder=self._encode_metres,
            point_head=self._decode_metres,
            inputs_embeds=self.input_embeddings(inputs),
            attention_mask=inputs["attention_mask"],
            horizons=inputs["horizon"],
            token_ids=self.token_ids,
            eos_token_id=self.tokenizer.eos_token_id,
            banned_token_ids=self._banned_tokens(),
            max_new_tokens=max_new_tokens,
            allow_points=allow_points,
        )

    def _encode_metres(self, points: Tensor, times: Tensor, times_known: Tensor) -> Tensor:
        return self.point_encoder(self.point_coordinates.encoder_input(points), times, times_known)

    def _decode_metres(self, hidden: Tensor, previous: Tensor) -> Tensor:
        return self.point_coordinates.to_metres(self.point_head(hidden), previous)

    @torch.no_grad()
    def predict_trajectory(self, batch: dict) -> TrajectoryPrediction:
        """Greedy waypoints at the question's horizon (never the batch's own answer), with execution flags."""
        inputs = self._model_inputs(batch, QUESTION_PREFIX)
        return self.trajectory_mode.predict(self, inputs, inputs["horizon"].cpu())

    @torch.no_grad()
    def generate_rationale(self, batch: dict) -> list[str]:
        """Stage-1 text: a rationale from the video, history and goal of each sample."""
        inputs = self._model_inputs(self._with_clip(batch), RATIONALE_QUESTION_PREFIX)
        result = self.decode_tokens(inputs, self.config.max_rationale_tokens, allow_points=False)
        return [self.tokenizer.decode(t, skip_special_tokens=True).strip() for t in result.tokens]

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict, **kwargs) -> Tensor:
        """(B, T, 3) per-step motions (dx, dy, dyaw) of the dataset's `action`, composing to the waypoints.

        The video is a dataset sample's clip (B, F, C, H, W), or a live frame (B, C, H, W) that joins
        the frames kept since `reset()`.
        """
        prediction = self.predict_trajectory(self._with_clip(batch))
        self.last_prediction = prediction
        return waypoints_to_actions(prediction.waypoints).to(self.device)

    @torch.no_grad()
    def select_action(self, batch: dict, **kwargs) -> Tensor:
        """One motion per call, as LeRobot's loops ask; re-plan after `n_action_steps` of each chunk.

        Every call's frame is kept (the video of a later re-plan needs it), re-planning or not.
        """
        batch = self._with_clip(batch)
        if not self._action_queue:
            chunk = self.predict_action_chunk(batch)
            self._action_queue.extend(chunk[:, : self.config.n_action_steps].transpose(0, 1))
        return self._action_queue.popleft()

    def reset(self) -> None:
        """Start a new episode: no queued motions, no kept frames."""
        self._action_queue: deque[Tensor] = deque()
        self._frames.clear()
        self.last_prediction: TrajectoryPrediction | None = None

    # ----- checkpoints --------------------------------------------------------------------------

    def _weights_to_save(self) -> dict[str, Tensor]:
        """Trainable weights only, unless the backbone cannot be rebuilt identically from its name."""
        state = self.state_dict()
        if not self.backbone.weights_reproducible:
            return {k: v.contiguous() for k, v in state.items()}
        trainable = {name for name, p in self.named_parameters() if p.requires_grad}
        if self.backbone.vision_in_checkpoint:
            vision = {id(p) for module in self.backbone.vision_modules for p in module.parameters()}
            trainable |= {name for name, p in self.named_parameters() if id(p) in vision}
        # The policy's own modules are saved frozen or not: a later stage trains what this one left.
        own = ("point_encoder.", "point_head.", "point_query", "point_coordinates.")
        return {k: v.contiguous() for k, v in state.items() if k in trainable or k.startswith(own)}

    def _save_pretrained(self, save_directory: Path, state_dict: dict[str, Tensor] | None = None) -> None:
        self._refuse_if_converted("save")
        folded = self._adapters_folded
        self._fold_adapters(False)  # a checkpoint holds the unmerged weights, whatever mode saves it
        try:
            weights = self._weights_to_save() if state_dict is None else state_dict
            broken = [k for k, value in weights.items() if not bool(torch.isfinite(value.float()).all())]
            if broken:
                raise FloatingPointError(
                    f"Refusing to save a checkpoint to {save_directory}: {len(broken)} of {len(weights)} "
                    f"tensors hold NaN or inf ({', '.join(broken[:3])}, ...)."
                )
            self.config._save_pretrained(save_directory)
            save_file(weights, str(Path(save_directory) / WEIGHTS_FILE))
        finally:
            self._fold_adapters(folded)

    def generate_model_card(
        self, dataset_repo_id: str, model_type: str, license: str | None, tags: list[str] | None, cfg=None,
        dataset_meta=None,
    ) -> ModelCard:  # fmt: skip
        """AutoTraces' own card for `push_model_to_hub` (LeRobot's generic one knows nothing of the model)."""
        return autotraces_model_card(
            self.config,
            repo_id=self.config.repo_id,
            dataset_repo_id=dataset_repo_id,
            output_dir=getattr(cfg, "output_dir", None),
            steps=getattr(cfg, "steps", None),
            batch_size=getattr(cfg, "batch_size", None),
        )

    @classmethod
    def from_pretrained(cls, pretrained_name_or_path: str | Path, **kwargs) -> "AutoTracesPolicy":
        """Load a checkpoint; one whose config.json asks to run a backbone's custom code is refused."""
        refuse_checkpoint_remote_code(
            pretrained_name_or_path,
            revision=kwargs.get("revision"),
            local_files_only=kwargs.get("local_files_only", False),
        )
        file, saved = read_checkpoint_config(
            pretrained_name_or_path, kwargs.get("revision"), kwargs.get("local_files_only", False)
        )
        check_ranges(saved, SETTING_RANGES, prefix=f"{file}: ")  # before anything is sized by it
        # The checkpoint's own weights replace whatever its init_checkpoint would have loaded.
        return super().from_pretrained(pretrained_name_or_path, start_from_init_checkpoint=False, **kwargs)

    @classmethod
    def _load_as_safetensor(cls, model: "AutoTracesPolicy", model_file: str, map_location: str, strict: bool):
        weights = load_weights(model_file)
        model._fold_adapters(False)  # new adapter weights must not land on weights holding the old ones
        if model._frame_cache is not None:
            model._frame_cache.clear()  # the checkpoint may carry another vision tower
        missing, unexpected = model.load_state_dict(weights, strict=False)
        if unexpected:
            raise ValueError(
                f"{model_file} holds weights this AutoTraces policy does not have: {unexpected[:5]}"
            )
        expected = set(model._weights_to_save())
        not_loaded = sorted(expected & set(missing))
        if not_loaded:
            raise ValueError(
                f"{model_file} lacks trained weights: {not_loaded[:5]} ({len(not_loaded)} in all)"
            )
        return model
