"""AutoTraces policy: LeRobot's API around `AutoTracesNetwork` (batches in, motions out, checkpoints).

The network (network.py) holds the weights and computes with them; the policy turns LeRobot batches into
its inputs, keeps the live frames and queued motions, and saves and loads checkpoints, as `ACTPolicy` does
around `ACT` and `SmolVLAPolicy` around `VLAFlowMatching`.
"""

import logging
from collections import deque
from pathlib import Path

import torch
from huggingface_hub import ModelCard
from lerobot.policies.pretrained import PreTrainedPolicy
from safetensors.torch import save_file
from torch import Tensor, nn

from .checkpoints.checkpoint_files import (
    checkpoint_file,
    load_weights,
    read_checkpoint_config,
    refuse_checkpoint_remote_code,
    refuse_processor_imports,
)
from .checkpoints.model_card import autotraces_model_card
from .configuration_autotraces import (
    MODULE_SETTINGS,
    SETTING_RANGES,
    AutoTracesConfig,
    apply_dataset_metadata,
)
from .dataset_contract import STATE_KEY
from .geometry import waypoints_to_actions
from .model.frame_buffer import FrameBuffer
from .model.generation import TrajectoryPrediction
from .model.network import AutoTracesNetwork
from .model.training_perturbations import drop_camera, feed_own_predictions, perturb_fed_points
from .prompting.batch_keys import (
    INDEX_KEY,
    QUESTION_PREFIX,
    RATIONALE_PREFIX,
    RATIONALE_QUESTION_PREFIX,
    RATIONALE_SOURCE_KEY,
    TRAJECTORY_PREFIX,
)
from .prompting.prompt_settings import check_prompt_settings
from .utils.setting_ranges import check_ranges

logger = logging.getLogger(__name__)

WEIGHTS_FILE = "model.safetensors"
# Vision features of the live clip (B, frames, n, D), kept frame by frame since `reset()`.
LIVE_FRAME_FEATURES_KEY = "autotraces.live_frame_features"
# The network's weights sit under this prefix in a checkpoint; those saved before the policy and the
# network were split (AutoTraces <= 65ce48f) have none, and are read with it added.
NETWORK_PREFIX = "model."


def with_network_prefix(weights: dict[str, Tensor]) -> dict[str, Tensor]:
    """A checkpoint's weights under `model.`, whichever layout saved them."""
    if any(key.startswith(NETWORK_PREFIX) for key in weights):
        return weights
    if weights:
        logger.info("The checkpoint predates the policy / network split: its weights are read under 'model.'")
    return {NETWORK_PREFIX + key: value for key, value in weights.items()}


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
        self.model = AutoTracesNetwork(config, (dataset_stats or {}).get(STATE_KEY))
        # The opt-in covers this load only: it is never written into config.json or train_config.json.
        config.trust_remote_code = False
        self._frames = FrameBuffer(config.video_frames, config.video_frame_stride)
        self._training_steps = 0
        if config.init_checkpoint and start_from_init_checkpoint:
            self._start_from(config.init_checkpoint)
        self.reset()

    @property
    def device(self) -> torch.device:
        return self.model.device

    def _start_from(self, checkpoint: str) -> None:
        """Another checkpoint's weights (e.g. stage 1's) start this run; they must fit the same modules."""
        file, saved = read_checkpoint_config(checkpoint)
        # A setting newer than the checkpoint is missing from its config.json: it was trained at the default.
        default = AutoTracesConfig()
        differ = [
            f"{key}={saved.get(key, getattr(default, key))!r} (this run: {getattr(self.config, key)!r})"
            for key in MODULE_SETTINGS
            if saved.get(key, getattr(default, key)) != getattr(self.config, key)
        ]
        if differ:
            raise ValueError(
                f"init_checkpoint {checkpoint!r} was trained with other modules: {', '.join(differ)} "
                f"(from {file}). Pass the same settings, or train without init_checkpoint."
            )
        self._load_as_safetensor(self, str(checkpoint_file(checkpoint, WEIGHTS_FILE)), "cpu", strict=False)
        logger.info("The run starts from the weights of %s.", checkpoint)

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
        processor = self.model.backbone.processor.video_processor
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
            features = self.model.backbone.frame_embeds(pixels)[:, 0]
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

    # ----- training -----------------------------------------------------------------------------

    def forward(self, batch: dict, reduction: str = "mean") -> tuple[Tensor, dict]:
        """Stage 2: CE on answer tokens + L1 on waypoints (eq. 4); stage 1: CE on the rationale."""
        cfg = self.config
        if cfg.stage == 1:
            inputs = self._rationale_inputs(batch)
        elif self.training:
            inputs = self._model_inputs(drop_camera(batch, cfg.video_key, cfg.camera_dropout))
            inputs = perturb_fed_points(inputs, cfg.fed_point_noise_m, cfg.history_dropout)
            inputs = feed_own_predictions(
                self.model, inputs, cfg.fed_own_prediction_rate, cfg.fed_own_prediction_passes
            )
        else:
            inputs = self._model_inputs(batch)
        loss, per_sample, info = self.model(inputs)
        if "point_l2_teacher" in info and self._logs_free_running_now():
            info["point_l2_free"] = self._free_running_l2(batch, inputs)
        if not bool(torch.isfinite(loss.detach())):
            frames = batch.get(INDEX_KEY)
            raise FloatingPointError(
                f"The loss is non-finite (text {info['text_loss']:.4g}, point {info['point_loss']:.4g}) on "
                f"dataset frames {frames.tolist() if frames is not None else '?'} with finite inputs: the "
                "weights or the learning rate diverged. Stopped before the optimizer applies it; lower "
                "--policy.optimizer_lr or resume from an earlier checkpoint."
            )
        return (per_sample, info) if reduction == "none" else (loss, info)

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
        nn.Module.train(self.model, False)
        try:
            prediction = self.predict_trajectory(batch)
        finally:
            nn.Module.train(self.model, True)
        target_mask = inputs["target_mask"]
        errors = []
        for row in range(target_mask.shape[0]):
            targets = inputs["point_targets"][row][target_mask[row]].float().cpu()
            count = min(len(targets), int(prediction.horizons[row]))
            if count:
                errors.append((prediction.waypoints[row, :count] - targets[:count]).norm(dim=-1).mean())
        return float(torch.stack(errors).mean()) if errors else float("nan")

    def wrap_with_peft(self, peft_config=None, peft_cli_overrides: dict | None = None):
        """AutoTraces applies LoRA itself (language model, new token rows, heads): say where to set it."""
        raise ValueError(
            "AutoTraces already trains LoRA adapters on its language model; drop the --peft.* options and "
            "use --policy.lora_r, --policy.lora_alpha, --policy.lora_dropout, --policy.lora_target_modules."
        )

    def get_optim_params(self) -> list[dict]:
        """Three groups (LoRA and vision; text head and new token rows; point modules), each at its rate."""
        return self.model.parameter_groups()

    # ----- inference ----------------------------------------------------------------------------

    @torch.no_grad()
    def predict_trajectory(self, batch: dict) -> TrajectoryPrediction:
        """Greedy waypoints at the question's horizon (never the batch's own answer), with execution flags."""
        return self.model.predict_trajectory(self._model_inputs(batch, QUESTION_PREFIX))

    @torch.no_grad()
    def generate_rationale(self, batch: dict) -> list[str]:
        """Stage-1 text: a rationale from the video, history and goal of each sample."""
        inputs = self._model_inputs(self._with_clip(batch), RATIONALE_QUESTION_PREFIX)
        return self.model.generate_text(inputs, self.config.max_rationale_tokens)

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
        """The network's trainable and own weights, or all of them where the backbone's name cannot rebuild
        its weights identically."""
        return {NETWORK_PREFIX + k: v.contiguous() for k, v in self.model.weights_to_save().items()}

    def _save_pretrained(self, save_directory: Path, state_dict: dict[str, Tensor] | None = None) -> None:
        self.model.refuse_if_converted("save")
        folded = self.model.adapters_folded
        self.model.fold_adapters(False)  # a checkpoint holds the unmerged weights, whatever mode saves it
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
            self.model.fold_adapters(folded)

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
        """Load a checkpoint; one whose config.json asks to run a backbone's custom code, or whose saved
        processors name code to run, is refused (lerobot-train and lerobot-eval load the policy first)."""
        refuse_checkpoint_remote_code(
            pretrained_name_or_path,
            revision=kwargs.get("revision"),
            local_files_only=kwargs.get("local_files_only", False),
        )
        trusted = getattr(kwargs.get("config"), "trust_remote_code", False)  # the command line's word
        refuse_processor_imports(pretrained_name_or_path, trusted is True, kwargs.get("revision"))
        file, saved = read_checkpoint_config(
            pretrained_name_or_path, kwargs.get("revision"), kwargs.get("local_files_only", False)
        )
        check_ranges(saved, SETTING_RANGES, prefix=f"{file}: ")  # before anything is sized by it
        # The checkpoint's own weights replace whatever its init_checkpoint would have loaded.
        return super().from_pretrained(pretrained_name_or_path, start_from_init_checkpoint=False, **kwargs)

    @classmethod
    def _load_as_safetensor(cls, model: "AutoTracesPolicy", model_file: str, map_location: str, strict: bool):
        weights = with_network_prefix(load_weights(model_file))
        model.model.fold_adapters(False)  # new adapter weights must not land on weights holding the old ones
        if model.model.frame_cache is not None:
            model.model.frame_cache.clear()  # the checkpoint may carry another vision tower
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
