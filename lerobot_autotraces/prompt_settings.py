"""The prompt step's settings a policy config implies, and the check that a batch was built with them."""

from typing import Any

from .batch_keys import PROMPT_SETTINGS_KEY
from .configuration_autotraces import AutoTracesConfig


def prompt_settings(config: AutoTracesConfig) -> dict[str, Any]:
    """The prompt step's settings that a policy with this config expects, as its get_config() writes them."""
    fps = config.dataset_fps or 1.0
    return {
        "backbone": config.backbone,
        "backbone_revision": config.backbone_revision,
        "trajectory_mode": config.trajectory_mode,
        "history_length": config.history_length,
        "max_horizon": config.max_horizon,
        "train_horizon_range": list(config.train_horizon_range),
        "inference_horizon": config.inference_horizon,
        "video_key": config.video_key,
        "video_frames": config.video_frames,
        "video_fps": fps / config.video_frame_stride,
        "waypoint_spacing_s": 1.0 / fps,
        "text_decimals": config.text_decimals,
        "default_task": config.default_task,
    }


def check_prompt_settings(batch: dict[str, Any], config: AutoTracesConfig) -> None:
    """Refuse a batch whose prompts were built with settings other than the policy's own.

    lerobot-train `--policy.path=CKPT` keeps CKPT's saved preprocessor whatever `--policy.*` changes,
    so without this a stage-2 run chained from stage 1 with another trajectory mode or horizon range
    would train and be evaluated on the old prompts.
    """
    used = batch.get(PROMPT_SETTINGS_KEY)
    if used is None:
        return
    expected = prompt_settings(config)
    differ = {k: (used.get(k), v) for k, v in expected.items() if used.get(k) != v}
    if differ:
        listed = ", ".join(f"{k}={got!r} (policy: {want!r})" for k, (got, want) in differ.items())
        raise ValueError(
            f"The preprocessor built these prompts with {listed}. It was saved with another checkpoint: "
            "lerobot-train --policy.path=CKPT keeps CKPT's preprocessor. To start from CKPT's weights with "
            "other settings, train with --policy.type=autotraces --policy.init_checkpoint=CKPT and the "
            "settings you want; to evaluate, edit the autotraces_prompt step in policy_preprocessor.json."
        )
