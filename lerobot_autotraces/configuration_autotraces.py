"""AutoTraces policy configuration (the `autotraces` policy type of lerobot-train)."""

import logging
from dataclasses import dataclass, field, fields
from typing import Any

from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.types import FeatureType, NormalizationMode

from .dataset_contract import ACTION_KEY, IMAGE_KEY, NAVIGATION_METADATA, STATE_KEY, read_navigation_metadata
from .model.optim import AutoTracesAdamWConfig, CosineWithWarmupRatioSchedulerConfig
from .model.point_coordinates import POINT_COORDINATES
from .prompting.trajectory_modes import trajectory_mode
from .utils.setting_ranges import Range, check_fields

logger = logging.getLogger(__name__)

# How a question may give the history and the goal (`context_waypoints`).
CONTEXT_WAYPOINTS = ("point", "text")
DEFAULT_TASK = "Navigate to the goal while respecting the people around you."
# Marks a setting that decides which weights exist and what they mean: an init_checkpoint must share it.
MODULE_SETTING = {"module_setting": True}

# The documented range of every setting that sizes memory or time (checked at construction, so also for
# a checkpoint's config.json before any weight is allocated).
SETTING_RANGES: dict[str, Range] = {
    "history_length": Range(1, 64, whole=True),
    "max_horizon": Range(1, 100, whole=True),
    "inference_horizon": Range(1, 100, whole=True),
    "n_action_steps": Range(1, 100, whole=True),
    "video_frames": Range(1, 64, whole=True),
    "video_frame_stride": Range(1, 100, whole=True),
    "text_decimals": Range(0, 6, whole=True),
    "answer_opening_waypoints": Range(0, 64, whole=True),
    "lora_r": Range(1, 1024, whole=True),
    "lora_alpha": Range(1, 4096),
    "lora_dropout": Range(0.0, 1.0),
    "point_num_frequencies": Range(1, 256, whole=True),
    "point_max_wavelength": Range(1e-3, 1e6),
    "point_min_wavelength": Range(1e-4, 1e6),
    "point_encoder_hidden": Range(1, 16384, whole=True),
    "point_head_hidden": Range(1, 16384, whole=True),
    "max_new_tokens": Range(1, 8192, whole=True, optional=True),  # None: derived from max_horizon
    "max_rationale_tokens": Range(1, 8192, whole=True),
    "frame_feature_cache_size": Range(0, 1_000_000, whole=True),
    "fed_point_noise_m": Range(0.0, 10.0),
    "fed_own_prediction_rate": Range(0.0, 1.0),
    "fed_own_prediction_passes": Range(1, 64, whole=True),
    "history_dropout": Range(0.0, 1.0),
    "camera_dropout": Range(0.0, 1.0),
    "free_running_log_every": Range(0, 1_000_000, whole=True),
    "text_loss_weight": Range(0.0, 1e3),
    "point_loss_weight": Range(0.0, 1e3),
    "optimizer_text_head_lr_scale": Range(0.0, 1e4),
    "optimizer_point_modules_lr_scale": Range(0.0, 1e4),
    "scheduler_warmup_ratio": Range(0.0, 1.0),
}


@PreTrainedConfig.register_subclass("autotraces")
@dataclass
class AutoTracesConfig(PreTrainedConfig):
    """AutoTraces: a VLM that reads history and goal as `<point>` tokens and writes future ones."""

    # Backbone: a hub id or local directory of a LLaVA-NeXT-Video / LLaVA-OneVision checkpoint, or
    # `tiny` (random test model built in-process) or `smollm2` (embedded offline SmolLM2-135M default).
    backbone: str = field(default="smollm2", metadata=MODULE_SETTING)
    # Hub revision of the backbone (commit, branch or tag).
    backbone_revision: str | None = field(default=None, metadata=MODULE_SETTING)
    # Run custom modelling code shipped with a hub backbone (never needed for the supported families).
    # Command line only: never saved, and a checkpoint whose config.json sets it is refused.
    trust_remote_code: bool = False
    # Training stage: 1 = chain-of-thought rationale text, 2 = trajectory.
    stage: int = 2
    # Checkpoint (directory or hub id) whose weights start a fresh run, e.g. stage 1's; unlike
    # --policy.path, this run's own settings build its prompts. Its modules must match (backbone, LoRA,
    # point encoder and head). A policy loaded from a checkpoint keeps that checkpoint's weights instead.
    init_checkpoint: str | None = None
    # How trajectories are written: `point` tokens (AutoTraces), `text` coordinates (LLaVA-Video
    # baseline) or `fixed` one-pass placeholders (UrbanGPT-style ablation).
    trajectory_mode: str = "point"

    # Number of past waypoints L in `observation.state` (the goal follows them).
    history_length: int = 8
    # Longest horizon T the policy is trained and asked for.
    max_horizon: int = field(default=20, metadata=MODULE_SETTING)
    # Range [min, max] from which the training horizon T is drawn per sample (paper: 5..10).
    train_horizon_range: tuple[int, int] = (5, 10)
    # Horizon asked for by `select_action` / `predict_action_chunk` when the caller names none.
    inference_horizon: int = 10
    # Predicted motions `select_action` executes before it re-plans (1 = re-plan at every step).
    n_action_steps: int = 1
    # Video frames fed to the VLM, ending at the current frame.
    video_frames: int = 9
    # Dataset frames between two video frames.
    video_frame_stride: int = 1
    # Camera feature used as the video; None picks `observation.images.front` or the first camera.
    image_key: str | None = None
    # Frame rate of the training dataset (one waypoint per frame); filled from the dataset's metadata.
    dataset_fps: float | None = None
    # Task text used when a sample carries none.
    default_task: str = DEFAULT_TASK
    # Decimals of coordinates written as text (`text` mode, or `context_waypoints=text`).
    text_decimals: int = 2
    # How the question gives the history and the goal: `point` (`<point>` tokens read by the PointEncoder,
    # the paper's) or `text` (coordinates the pretrained LM already reads; the answer stays `<point>`s).
    context_waypoints: str = "point"
    # History waypoints (the last ones) the `point` answer opens with, fed again as `<point>`s right after
    # `<point_start>`, so its first waypoint is decoded, as every later one is, from the state of a fed
    # point of the robot's own motion; inference writes the same opening. 0 = the paper's answer.
    answer_opening_waypoints: int = 0

    # LoRA rank and alpha on the language model (paper: r = alpha = 32).
    lora_r: int = field(default=32, metadata=MODULE_SETTING)
    lora_alpha: int = field(default=32, metadata=MODULE_SETTING)
    # LoRA dropout.
    lora_dropout: float = 0.05
    # Regex of the language-model linear layers that get LoRA (the vision tower never does).
    lora_target_modules: str = field(
        default=r".*language_model.*\.(q_proj|k_proj|v_proj|o_proj|gate_proj|up_proj|down_proj)",
        metadata=MODULE_SETTING,
    )
    # Freeze the vision tower and projector; None = freeze only when they are pretrained.
    freeze_vision: bool | None = None
    # Frames whose frozen vision features are kept in memory and reused across steps, epochs and
    # re-predictions (least recently used beyond; ~21 KB a frame on `smollm2`; 0 = recompute every time).
    frame_feature_cache_size: int = 20_000
    # Train the language-model output head (the paper's "text head").
    train_text_head: bool = field(default=True, metadata=MODULE_SETTING)
    # Recompute activations in backward to save memory.
    gradient_checkpointing: bool = False
    # Fold the LoRA deltas and new token rows into the weights they adapt while in eval() (train() unfolds
    # them), so a decode step costs the plain backbone's; float32 backbones only, where unfolding is exact.
    merge_adapters_at_inference: bool = True
    # eval() casts the language model to this dtype (float32: unchanged; bfloat16: half the weight
    # traffic, rounded weights). One way: such a policy refuses train(); checkpoints keep float32.
    inference_dtype: str = "float32"
    # eval() quantises the decoder layers' linear layers to int8 (PyTorch dynamic quantisation, CPU only).
    # One way, like inference_dtype.
    inference_int8: bool = False
    # eval() compiles the language model's KV-cached decode step with torch.compile (the first re-plans
    # pay the compilation; exact up to kernel rounding).
    compile_decode: bool = False

    # Sinusoidal frequencies per coordinate in the PointEncoder.
    point_num_frequencies: int = field(default=32, metadata=MODULE_SETTING)
    # Longest wavelength of the sinusoidal encoding, in metres.
    point_max_wavelength: float = field(default=200.0, metadata=MODULE_SETTING)
    # Shortest wavelength, in metres: finer features only encode the noise of fed-back predictions.
    point_min_wavelength: float = field(default=0.5, metadata=MODULE_SETTING)
    # Add each waypoint's time step and the answer waypoints still to come to its PointEncoder input,
    # so the LLM closes an answer after exactly T points; False = the paper's coordinates-only encoder.
    point_time_encoding: bool = field(default=True, metadata=MODULE_SETTING)
    # What the PointEncoder reads and the PointHead regresses: `metres` (raw), `normalized` (divided by
    # the dataset's waypoint scale, saved with the checkpoint), `increments` (the head regresses steps) or
    # `velocity_residual` (the head regresses each waypoint's offset from constant velocity).
    point_coordinates: str = field(default="metres", metadata=MODULE_SETTING)
    # Hidden width of the PointEncoder MLP.
    point_encoder_hidden: int = field(default=1024, metadata=MODULE_SETTING)
    # Hidden width of the PointHead MLP.
    point_head_hidden: int = field(default=1024, metadata=MODULE_SETTING)
    # LayerNorm on the hidden state the PointHead reads: the language model's last state is mostly one
    # vector shared by every sample, and the part that tells samples apart is a few per cent of its norm.
    point_head_input_norm: bool = field(default=False, metadata=MODULE_SETTING)

    # Std (metres) of Gaussian noise added to the answer waypoints fed back as `<point>` inputs in stage-2
    # training (the targets stay exact), so the model cannot just continue the previous fed point and
    # must read the history, goal and camera (exposure bias of teacher forcing). 0 = plain teacher forcing.
    fed_point_noise_m: float = 0.0
    # Probability, per answer waypoint fed back in stage-2 training, of feeding the model's own prediction of
    # it instead of the truth (parallel scheduled sampling, Duckworth et al. 2019): the waypoints are first
    # predicted without gradient from the fed ones, so training sees the prefixes inference writes itself.
    fed_own_prediction_rate: float = 0.0
    # Prediction passes before the training pass: pass k predicts from the prefix pass k-1 fed, so more
    # passes bring the chosen points closer to free-running ones (each costs a forward without gradient).
    fed_own_prediction_passes: int = 1
    # Probability, per stage-2 training sample, of feeding the past waypoints as zeros (standing still), so
    # the answer cannot rest on extrapolating the history alone (ChauffeurNet's past-motion dropout).
    history_dropout: float = 0.0
    # Probability, per stage-2 training sample, of feeding every frame of its clip as its own mean colour
    # (the evaluation's camera-withheld input), so the answer cannot rest on recognising the recording.
    camera_dropout: float = 0.0
    # Every this many stage-2 training steps, also decode the batch's questions greedily and log the
    # free-running waypoint error `point_l2_free` beside the teacher-forced `point_l2_teacher` (0 = never).
    free_running_log_every: int = 10

    # Weight of the cross-entropy on answer tokens (structure, length, end of sequence).
    text_loss_weight: float = 1.0
    # Weight of the L1 loss on decoded waypoints (paper eq. 4).
    point_loss_weight: float = 1.0
    # Skip stage-1 samples without a rationale instead of raising.
    skip_missing_rationale: bool = False
    # Language-annotation style that holds the chain-of-thought rationale.
    rationale_style: str = "cot"
    # Cap on generated tokens; None = enough for `max_horizon` in the current mode.
    max_new_tokens: int | None = None
    # Cap on generated rationale tokens (stage 1 text generation).
    max_rationale_tokens: int = 256

    # Parameter dtype of the backbone: float32, bfloat16 or float16 (non-float32 turns on mixed precision).
    dtype: str = "float32"
    # Load the backbone in 4 bit (QLoRA; needs bitsandbytes and CUDA).
    load_in_4bit: bool = False
    # Attention implementation passed to transformers (None = its default).
    attn_implementation: str | None = None

    # Peak learning rate; None = the paper's per stage (2e-5 stage 1, 2e-4 stage 2).
    optimizer_lr: float | None = None
    # Learning-rate multiplier of the text head and the new token rows, which start untrained.
    optimizer_text_head_lr_scale: float = 1.0
    # Learning-rate multiplier of the PointEncoder, PointHead and `fixed` query (randomly initialised).
    optimizer_point_modules_lr_scale: float = 1.0
    # AdamW weight decay.
    optimizer_weight_decay: float = 0.0
    # Gradient clipping norm.
    optimizer_grad_clip_norm: float = 1.0
    # Use 8-bit AdamW when bitsandbytes and CUDA are available.
    optimizer_use_8bit: bool = True
    # Share of steps spent warming up before the cosine decay (the paper warms up for 1 per cent).
    scheduler_warmup_ratio: float = 0.01

    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.IDENTITY,
            "ACTION": NormalizationMode.IDENTITY,
        }
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        check_fields(self, SETTING_RANGES)
        if self.stage not in (1, 2):
            raise ValueError(f"stage must be 1 (rationale) or 2 (trajectory), got {self.stage}.")
        trajectory_mode(self.trajectory_mode)  # refuses a name no mode has
        if self.context_waypoints not in CONTEXT_WAYPOINTS:
            raise ValueError(
                f"context_waypoints must be one of {CONTEXT_WAYPOINTS}, got {self.context_waypoints!r}."
            )
        opening = self.answer_opening_waypoints
        opens = trajectory_mode(self.trajectory_mode).opens_with_history
        if opening and (opening > self.history_length or not opens):
            raise ValueError(
                f"answer_opening_waypoints={opening} needs trajectory_mode=point and at most history_length="
                f"{self.history_length} waypoints (trajectory_mode={self.trajectory_mode!r})."
            )
        low, high = self.train_horizon_range
        if not 1 <= low <= high <= self.max_horizon:
            raise ValueError(
                f"train_horizon_range {self.train_horizon_range} must satisfy 1 <= min <= max <= "
                f"max_horizon ({self.max_horizon})."
            )
        if not 1 <= self.inference_horizon <= self.max_horizon:
            raise ValueError(f"inference_horizon must be in [1, {self.max_horizon}].")
        if not 1 <= self.n_action_steps <= self.inference_horizon:
            raise ValueError(
                f"n_action_steps must be in [1, inference_horizon={self.inference_horizon}], "
                f"got {self.n_action_steps}."
            )
        if self.point_coordinates not in POINT_COORDINATES:
            raise ValueError(
                f"point_coordinates must be one of {POINT_COORDINATES}, got {self.point_coordinates!r}."
            )
        if self.dtype not in ("float32", "bfloat16", "float16"):
            raise ValueError(f"dtype must be float32, bfloat16 or float16, got {self.dtype!r}.")
        if self.inference_dtype not in ("float32", "bfloat16"):
            raise ValueError(f"inference_dtype must be float32 or bfloat16, got {self.inference_dtype!r}.")
        if self.inference_int8 and (self.inference_dtype != "float32" or self.dtype != "float32"):
            raise ValueError(
                "inference_int8 quantises a float32 model: leave dtype and inference_dtype float32."
            )

    def _save_pretrained(self, save_directory) -> None:
        """config.json never carries `trust_remote_code`: a checkpoint cannot grant it to whoever loads it."""
        trust, self.trust_remote_code = self.trust_remote_code, False
        try:
            super()._save_pretrained(save_directory)
        finally:
            self.trust_remote_code = trust

    @property
    def learning_rate(self) -> float:
        """The paper's learning rate for the current stage unless one is given."""
        if self.optimizer_lr is not None:
            return self.optimizer_lr
        return 2e-5 if self.stage == 1 else 2e-4

    @property
    def state_dim(self) -> int:
        """`observation.state` holds L past waypoints then the goal, (x, y) each."""
        return 2 * self.history_length + 2

    @property
    def video_key(self) -> str:
        """The camera feature used as the VLM's video."""
        if self.image_key:
            return self.image_key
        cameras = [k for k, ft in self.input_features.items() if ft.type is FeatureType.VISUAL]
        if IMAGE_KEY in cameras or not cameras:
            return IMAGE_KEY
        return cameras[0]

    def validate_features(self) -> None:
        """Check the dataset contract (README: the task and the dataset contract); name what breaks it."""
        if self.video_key not in self.input_features:
            raise ValueError(
                f"AutoTraces needs the camera feature '{self.video_key}' (dataset contract); the dataset "
                f"has {sorted(self.input_features)}. Set --policy.image_key to another camera."
            )
        state = self.input_features.get(STATE_KEY)
        if state is None:
            raise ValueError(
                f"AutoTraces needs '{STATE_KEY}' (past waypoints then goal, in the robot frame); the dataset "
                f"has {sorted(self.input_features)}."
            )
        if len(state.shape) != 1 or state.shape[0] < 4 or state.shape[0] % 2:
            raise ValueError(
                f"'{STATE_KEY}' must have shape (2L+2,) for L past waypoints and a goal; got {state.shape}."
            )
        if state.shape[0] != self.state_dim:
            logger.warning(
                "'%s' has %d values: using history_length=%d instead of %d.",
                STATE_KEY,
                state.shape[0],
                state.shape[0] // 2 - 1,
                self.history_length,
            )
            self.history_length = state.shape[0] // 2 - 1
        action = self.output_features.get(ACTION_KEY)
        if action is None:
            raise ValueError(
                f"AutoTraces needs '{ACTION_KEY}' = (dx, dy, dyaw) per step; the dataset has none."
            )
        if tuple(action.shape) != (3,):
            raise ValueError(f"'{ACTION_KEY}' must have shape (3,) = (dx, dy, dyaw); got {action.shape}.")

    def get_optimizer_preset(self) -> AutoTracesAdamWConfig:
        return AutoTracesAdamWConfig(
            lr=self.learning_rate,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
            use_8bit=self.optimizer_use_8bit,
        )

    def get_scheduler_preset(self) -> CosineWithWarmupRatioSchedulerConfig:
        return CosineWithWarmupRatioSchedulerConfig(warmup_ratio=self.scheduler_warmup_ratio)

    @property
    def observation_delta_indices(self) -> list[int]:
        return [-(self.video_frames - 1 - i) * self.video_frame_stride for i in range(self.video_frames)]

    @property
    def action_delta_indices(self) -> list[int]:
        return list(range(self.max_horizon))

    @property
    def reward_delta_indices(self) -> None:
        return None


def apply_dataset_metadata(config: AutoTracesConfig, dataset_meta: Any | None) -> None:
    """Fill the dataset's frame rate into the config and check the converters' metadata against it."""
    if dataset_meta is None:
        return
    config.dataset_fps = float(dataset_meta.fps)
    navigation = read_navigation_metadata(dataset_meta.root) if getattr(dataset_meta, "root", None) else None
    if navigation is None:
        logger.warning(
            "Dataset %s has no %s: taking history_length=%d from observation.state and one waypoint "
            "every %.3g s from its fps.",
            getattr(dataset_meta, "repo_id", "?"),
            NAVIGATION_METADATA,
            config.history_length,
            1.0 / config.dataset_fps,
        )
        return
    history = navigation.get("history_length")
    if history is not None and int(history) != config.history_length:
        raise ValueError(
            f"The dataset's {NAVIGATION_METADATA} says history_length={history}, but observation.state "
            f"holds {config.history_length} past waypoints."
        )
    spacing = navigation.get("waypoint_spacing_s")
    if spacing is not None and abs(float(spacing) * config.dataset_fps - 1.0) > 1e-6:
        raise ValueError(
            f"The dataset's {NAVIGATION_METADATA} says waypoint_spacing_s={spacing}, but its fps is "
            f"{config.dataset_fps}: the contract stores one waypoint per frame."
        )
    goal_steps = navigation.get("goal_horizon_steps")
    if goal_steps is None and navigation.get("goal_horizon_s") is not None:
        goal_steps = round(float(navigation["goal_horizon_s"]) * config.dataset_fps)
    longest = max(config.train_horizon_range[1], config.inference_horizon)
    if goal_steps is not None and int(goal_steps) <= longest:
        logger.warning(
            "The dataset's goal lies %d steps ahead, not further than the horizon T=%d the policy is "
            "trained or asked for: the goal can be the last target itself (a given answer, not a "
            "destination). Convert with a longer --goal_horizon_s.",
            int(goal_steps),
            longest,
        )


# The settings marked MODULE_SETTING, in declaration order.
MODULE_SETTINGS = tuple(f.name for f in fields(AutoTracesConfig) if f.metadata.get("module_setting"))
