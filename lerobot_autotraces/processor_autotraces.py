"""AutoTraces processors: rationale extraction, the prompt step (saved in policy_preprocessor.json)."""

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from lerobot.configs.types import PipelineFeatureType, PolicyFeature
from lerobot.lerobot_types import TransitionKey
from lerobot.processor import (
    EnvTransition,
    PolicyAction,
    PolicyProcessorPipeline,
    ProcessorStep,
    ProcessorStepRegistry,
    make_default_policy_processor_steps,
    make_policy_processor_pipelines,
)
from torch import Tensor

from .backbones import load_processor
from .configuration_autotraces import AutoTracesConfig
from .dataset_contract import ACTION_KEY, STATE_KEY
from .geometry import compose_actions, split_state
from .model.tokenization import add_trajectory_tokens
from .prompting.batch_keys import (
    HORIZON_KEY,
    INDEX_KEY,
    PROMPT_SETTINGS_KEY,
    QUESTION_PREFIX,
    RATIONALE_KEY,
    RATIONALE_PREFIX,
    RATIONALE_QUESTION_PREFIX,
    RATIONALE_SOURCE_KEY,
    TRAJECTORY_PREFIX,
)
from .prompting.chat_format import video_chat_template
from .prompting.prompt import PromptBuilder
from .prompting.prompt_settings import PromptSettings
from .prompting.rationale import batch_rationales, load_rationale_table
from .prompting.trajectory_modes import trajectory_mode
from .utils.finite_inputs import check_finite

logger = logging.getLogger(__name__)


@dataclass
@ProcessorStepRegistry.register(name="autotraces_rationale")
class AutoTracesRationaleStep(ProcessorStep):
    """Attaches each sample's rationale (stage 1) before batching drops the language columns.

    Read from the sample's language columns when they are there, else looked up by frame `index`
    in the training dataset's parquet files (LeRobot's collate function drops those columns).
    """

    style: str = "cot"
    # Root of the training dataset whose rationales are looked up by frame index (absolute).
    dataset_root: str | None = None

    _table: dict[int, str] | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        if self.dataset_root:
            self.dataset_root = str(Path(self.dataset_root).resolve())

    def _lookup_table(self) -> dict[int, str]:
        """Loaded on first use from `dataset_root`; the policy checks it is the dataset it trains on."""
        if self._table is None:
            root = Path(self.dataset_root) if self.dataset_root else None
            self._table = load_rationale_table(root, self.style) if root and root.is_dir() else {}
        return self._table

    def __call__(self, transition: EnvTransition) -> EnvTransition:
        data = dict(transition.get(TransitionKey.COMPLEMENTARY_DATA) or {})
        events, persistent = data.get("language_events"), data.get("language_persistent")
        index = data.get("index")
        if events is not None or persistent is not None:
            tasks = data.get("task")
            batch_size = len(tasks) if isinstance(tasks, list) else 1
            rationales = batch_rationales(events, persistent, self.style, batch_size)
        elif isinstance(index, Tensor) and self._lookup_table():
            rationales = [self._table.get(int(i)) for i in index.flatten().tolist()]
            data[RATIONALE_SOURCE_KEY] = self.dataset_root
        else:
            return transition
        data[RATIONALE_KEY] = rationales
        new = transition.copy()
        new[TransitionKey.COMPLEMENTARY_DATA] = data
        return new

    def get_config(self) -> dict[str, Any]:
        return {"style": self.style, "dataset_root": self.dataset_root}

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        return features


@dataclass
@ProcessorStepRegistry.register(name="autotraces_prompt")
class AutoTracesPromptStep(PromptSettings, ProcessorStep):
    """Turns observations (and, in training, the action chunk or rationale) into VLM prompts.

    Every batch gets the questions: the prompt for T = `batch["info"]["horizon"]` (int, list or tensor)
    or `inference_horizon`, ending where generation starts, and the stage-1 rationale prompt. A batch
    that carries `action` also gets the teacher-forced example (T drawn per sample from
    `train_horizon_range`, the answer appended); one with rationales, the stage-1 example. The video
    itself is left to the policy, which keeps past frames when a live loop sends one at a time.
    """

    _builder: PromptBuilder = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.train_horizon_range = tuple(self.train_horizon_range)
        processor = load_processor(self.backbone, revision=self.backbone_revision)
        token_ids = add_trajectory_tokens(processor.tokenizer)
        video_token = processor.video_token
        self._builder = PromptBuilder(
            tokenizer=processor.tokenizer,
            token_ids=token_ids,
            video_token=video_token,
            video_token_id=processor.tokenizer.convert_tokens_to_ids(video_token),
            video_tokens=self._count_video_tokens(processor, video_token),
            mode=trajectory_mode(self.trajectory_mode),
            video_frames=self.video_frames,
            video_fps=self.video_fps,
            waypoint_spacing_s=self.waypoint_spacing_s,
            max_horizon=self.max_horizon,
            chat_template=video_chat_template(processor),
            decimals=self.text_decimals,
            context_waypoints=self.context_waypoints,
            answer_opening_waypoints=self.answer_opening_waypoints,
        )

    @property
    def builder(self) -> PromptBuilder:
        return self._builder

    def _count_video_tokens(self, processor: Any, video_token: str) -> int:
        """Ask the backbone's own processor how many placeholders one clip expands to."""
        clip = torch.zeros(self.video_frames, 3, 120, 160, dtype=torch.uint8)
        ids = processor(text=[video_token], videos=[clip], return_tensors="pt")["input_ids"][0]
        return int((ids == processor.tokenizer.convert_tokens_to_ids(video_token)).sum())

    def _training_horizons(self, valid: Tensor) -> list[int]:
        """T per sample, drawn from `train_horizon_range` and cut to the sample's real future steps."""
        low, high = self.train_horizon_range
        drawn = torch.randint(low, high + 1, (len(valid),))
        return torch.minimum(drawn, valid).tolist()

    def _asked_horizons(self, info: dict, batch_size: int) -> list[int]:
        """T per sample of the question: the one `info` names, else `inference_horizon`."""
        requested = info.get(HORIZON_KEY, self.inference_horizon)
        if isinstance(requested, Tensor):
            requested = requested.flatten().tolist()
        if isinstance(requested, int | float):
            requested = [requested] * batch_size
        horizons = [int(h) for h in requested]
        if len(horizons) != batch_size or not all(1 <= h <= self.max_horizon for h in horizons):
            raise ValueError(f"horizon must be in [1, {self.max_horizon}] per sample, got {requested}.")
        return horizons

    def __call__(self, transition: EnvTransition) -> EnvTransition:
        observation = transition.get(TransitionKey.OBSERVATION) or {}
        data = dict(transition.get(TransitionKey.COMPLEMENTARY_DATA) or {})
        action = transition.get(TransitionKey.ACTION)
        if STATE_KEY not in observation or self.video_key not in observation:
            raise KeyError(f"AutoTraces needs '{STATE_KEY}' and '{self.video_key}' in the observation.")
        state = observation[STATE_KEY]
        state = state[:, -1] if state.dim() == 3 else state
        batch_size = state.shape[0]
        check_finite(state, STATE_KEY, data)
        history, goal = split_state(state.float().cpu(), self.history_length)
        tasks = data.get("task") or [self.default_task] * batch_size
        tasks = [tasks] if isinstance(tasks, str) else [task or self.default_task for task in tasks]

        def encode_all(prefix: str, encode) -> None:
            encoded = [encode(i) for i in range(batch_size)]
            data.update({prefix + k: v for k, v in self._builder.collate(encoded).items()})

        asked = self._asked_horizons(transition.get(TransitionKey.INFO) or {}, batch_size)
        encode_all(QUESTION_PREFIX, lambda i: self._builder.encode(history[i], goal[i], tasks[i], asked[i]))
        encode_all(
            RATIONALE_QUESTION_PREFIX,
            lambda i: self._builder.encode(history[i], goal[i], tasks[i], 1, stage=1),
        )
        if action is not None:
            future, valid = self._real_future(action, data)
            trained = self._training_horizons(valid)
            mode = self._builder.mode
            keep = [mode.answer_length(real, t) for real, t in zip(valid.tolist(), trained, strict=True)]
            encode_all(
                TRAJECTORY_PREFIX,
                lambda i: self._builder.encode(
                    history[i],
                    goal[i],
                    tasks[i],
                    max(trained[i], 1),
                    future=future[i, : min(keep[i], self.max_horizon)] if trained[i] > 0 else None,
                ),
            )
        rationales = data.get(RATIONALE_KEY)
        if rationales is not None:
            encode_all(
                RATIONALE_PREFIX,
                lambda i: self._builder.encode(
                    history[i], goal[i], tasks[i], 1, rationale=rationales[i], stage=1
                ),
            )
            data[RATIONALE_PREFIX + "present"] = torch.tensor([r is not None for r in rationales])
        index = data.get("index")
        if isinstance(index, Tensor):
            data[INDEX_KEY] = index.flatten()
        data[PROMPT_SETTINGS_KEY] = self.get_config()
        new = transition.copy()
        new[TransitionKey.COMPLEMENTARY_DATA] = data
        return new

    @staticmethod
    def _real_future(action: Tensor, data: dict) -> tuple[Tensor, Tensor]:
        """(B, T, 2) future waypoints composed from the action chunk, and each sample's real steps."""
        chunk = action.float().cpu()
        pad = data.get("action_is_pad")
        pad = torch.zeros(chunk.shape[:2], dtype=torch.bool) if pad is None else pad.cpu().bool()
        # Waypoints after the first padded step are not real: count the leading valid ones.
        real = (~pad).long().cumprod(dim=1)
        check_finite(chunk, ACTION_KEY, data, valid=real.bool())
        return compose_actions(chunk)[..., :2], real.sum(dim=1)

    def get_config(self) -> dict[str, Any]:
        return self.prompt_settings()

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        return features


def make_prompt_step(config: AutoTracesConfig) -> AutoTracesPromptStep:
    """The prompt step a policy with this config expects (the policy shares its tokenizer)."""
    return AutoTracesPromptStep(**PromptSettings.of(config).prompt_settings())


def _dataset_root(config: AutoTracesConfig) -> str | None:
    """The training dataset's root, which `make_policy` leaves on the config."""
    meta = getattr(config, "_runtime_dataset_meta", None)
    root = getattr(meta, "root", None)
    return str(root) if root is not None else None


def make_autotraces_pre_post_processors(
    config: AutoTracesConfig,
    dataset_stats: dict[str, dict[str, Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """Pre: rename, rationale, batch, normalise (identity: metres stay metres), prompt, device."""
    steps = make_default_policy_processor_steps(config, dataset_stats)
    input_steps: list[ProcessorStep] = [
        steps.rename_observations,
        AutoTracesRationaleStep(style=config.rationale_style, dataset_root=_dataset_root(config)),
        steps.add_batch_dim,
        steps.normalize,
        make_prompt_step(config),
        steps.to_device,
    ]
    output_steps: list[ProcessorStep] = [steps.unnormalize, steps.to_cpu]
    return make_policy_processor_pipelines(input_steps=input_steps, output_steps=output_steps)
