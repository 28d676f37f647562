"""The Hub model card of an AutoTraces checkpoint: what it is, what it was trained on, how to load it."""

from pathlib import Path

from huggingface_hub import ModelCard, ModelCardData

from ..configuration_autotraces import AutoTracesConfig
from ..prompting.trajectory_modes import trajectory_mode

PAPER = "AutoTraces: Autoregressive Trajectory Forecasting via Multimodal Large Language Models (CVPR 2026)"
STAGES = {1: "1 (chain-of-thought rationales)", 2: "2 (trajectories)"}
# Where autotraces-eval writes its table when pointed at the run's own output folder.
EVALUATION_TABLE = Path("eval") / "metrics.md"

TEMPLATE = """---
{{ card_data }}
---

# {{ repo_id }}

An AutoTraces navigation policy for [LeRobot](https://github.com/huggingface/lerobot): a vision-language
model reads the video, the past waypoints and the goal as `<point>` tokens and writes the future
waypoints ({{ paper }}).

| | |
|---|---|
| backbone | `{{ backbone }}`{{ revision }} |
| training dataset | `{{ dataset }}` |
| stage | {{ stage }} |
| trajectory mode | {{ mode }} |
| history | {{ history }} past waypoints and the goal |
| horizons | trained at T = {{ train_low }}-{{ train_high }}; asked for up to {{ max_horizon }} |
| video | {{ frames }} frames, one every {{ stride }} dataset frames |
| LoRA | r = {{ lora_r }}, alpha = {{ lora_alpha }} |
{% if init_checkpoint %}| started from | `{{ init_checkpoint }}` |
{% endif %}{% if steps %}| training | {{ steps }} steps at batch {{ batch_size }} |
{% endif %}
## Use

```bash
pip install lerobot_policy_autotraces
lerobot-eval --policy.path={{ repo_id }} --env.type=autotraces_social_nav --env.task=office \\
  --eval.n_episodes=20 --eval.batch_size=4 --seed=1000 --output_dir=OUT
autotraces-eval --policy.path={{ repo_id }} --dataset.root=PATH_TO_A_LEROBOT_DATASET --output_dir=eval
```

```python
from lerobot.policies.factory import make_pre_post_processors
from lerobot_autotraces import AutoTracesPolicy

policy = AutoTracesPolicy.from_pretrained("{{ repo_id }}")
pre, post = make_pre_post_processors(policy.config, pretrained_path="{{ repo_id }}")
prediction = policy.predict_trajectory(pre(observation))  # waypoints (B, T, 2) in the robot frame
```

Loading never runs code from the repository: weights are safetensors, and a `config.json` that asks for a
backbone's custom code is refused.
{% if evaluation %}
## Evaluation

{{ evaluation }}
{% endif %}"""


def autotraces_model_card(
    config: AutoTracesConfig, repo_id: str, dataset_repo_id: str, output_dir: str | Path | None = None,
    steps: int | None = None, batch_size: int | None = None,
) -> ModelCard:  # fmt: skip
    """The card pushed with a checkpoint; it carries the run's evaluation table when one was written."""
    card_data = ModelCardData(
        license=config.license or "apache-2.0",
        library_name="lerobot",
        pipeline_tag="robotics",
        tags=sorted({*(config.tags or []), "robotics", "lerobot", "autotraces", "navigation"}),
        model_name="autotraces",
        datasets=dataset_repo_id,
        base_model=config.backbone if "/" in config.backbone else None,
    )
    table = Path(output_dir) / EVALUATION_TABLE if output_dir else None
    low, high = config.train_horizon_range
    card = ModelCard.from_template(
        card_data,
        template_str=TEMPLATE,
        repo_id=repo_id,
        paper=PAPER,
        backbone=config.backbone,
        revision=f" at `{config.backbone_revision}`" if config.backbone_revision else "",
        dataset=dataset_repo_id,
        stage=STAGES[config.stage],
        mode=trajectory_mode(config.trajectory_mode).description,
        history=config.history_length,
        train_low=low,
        train_high=high,
        max_horizon=config.max_horizon,
        frames=config.video_frames,
        stride=config.video_frame_stride,
        lora_r=config.lora_r,
        lora_alpha=config.lora_alpha,
        init_checkpoint=config.init_checkpoint,
        steps=steps,
        batch_size=batch_size,
        evaluation=table.read_text() if table is not None and table.is_file() else None,
    )
    return card
