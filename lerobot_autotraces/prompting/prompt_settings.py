"""The settings a prompt is built with, declared once: the prompt step holds them, saves them in
`policy_preprocessor.json`, stamps them on every batch, and the policy checks a batch against its own."""

from dataclasses import dataclass, fields
from typing import Any

from ..configuration_autotraces import AutoTracesConfig
from ..dataset_contract import IMAGE_KEY
from .batch_keys import PROMPT_SETTINGS_KEY


@dataclass
class PromptSettings:
    """What shapes a prompt (the processor step's fields, as its saved config lists them)."""

    # Backbone whose tokenizer and chat template write the prompt (`--policy.backbone`).
    backbone: str = "smollm2"
    # Hub revision of that backbone.
    backbone_revision: str | None = None
    # How the answer is written: point, text or fixed.
    trajectory_mode: str = "point"
    # Past waypoints in the question.
    history_length: int = 8
    # Longest horizon T a question may ask.
    max_horizon: int = 20
    # Training horizons T, drawn per sample (inclusive).
    train_horizon_range: tuple[int, int] = (5, 10)
    # T asked at inference unless the batch names one.
    inference_horizon: int = 10
    # Camera key whose clip the question shows.
    video_key: str = IMAGE_KEY
    # Frames of the clip.
    video_frames: int = 9
    # Their rate (Hz), as the chat template states it.
    video_fps: float = 1.0
    # Time between waypoints (s), as the question states it.
    waypoint_spacing_s: float = 1.0
    # Decimals of coordinates written as text.
    text_decimals: int = 2
    # History and goal as `<point>` tokens (`point`) or as coordinates in text (`text`).
    context_waypoints: str = "point"
    # History waypoints the `point` answer opens with, fed again after `<point_start>`.
    answer_opening_waypoints: int = 0
    # Task line of a sample that names none.
    default_task: str = ""

    @classmethod
    def of(cls, config: AutoTracesConfig) -> "PromptSettings":
        """The settings a policy with this config expects (the rates follow from the dataset's)."""
        fps = config.dataset_fps or 1.0
        derived = {"video_fps": fps / config.video_frame_stride, "waypoint_spacing_s": 1.0 / fps}
        names = [f.name for f in fields(cls)]
        return cls(**{name: derived[name] if name in derived else getattr(config, name) for name in names})

    def prompt_settings(self) -> dict[str, Any]:
        """The settings as JSON values (the horizon range as a list), as saved and stamped on batches."""
        values = {f.name: getattr(self, f.name) for f in fields(PromptSettings)}
        return {**values, "train_horizon_range": list(values["train_horizon_range"])}


def check_prompt_settings(batch: dict[str, Any], config: AutoTracesConfig) -> None:
    """Refuse a batch whose prompts were built with settings other than the policy's own.

    lerobot-train `--policy.path=CKPT` keeps CKPT's saved preprocessor whatever `--policy.*` changes,
    so without this a stage-2 run chained from stage 1 with another trajectory mode or horizon range
    would train and be evaluated on the old prompts.
    """
    used = batch.get(PROMPT_SETTINGS_KEY)
    if used is None:
        return
    expected = PromptSettings.of(config).prompt_settings()
    differ = {k: (used.get(k), v) for k, v in expected.items() if used.get(k) != v}
    if differ:
        listed = ", ".join(f"{k}={got!r} (policy: {want!r})" for k, (got, want) in differ.items())
        raise ValueError(
            f"The preprocessor built these prompts with {listed}. It was saved with another checkpoint: "
            "lerobot-train --policy.path=CKPT keeps CKPT's preprocessor. To start from CKPT's weights with "
            "other settings, train with --policy.type=autotraces --policy.init_checkpoint=CKPT and the "
            "settings you want; to evaluate, edit the autotraces_prompt step in policy_preprocessor.json."
        )
