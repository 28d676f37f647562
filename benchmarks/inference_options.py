"""What each inference speed option buys and costs: latency against the change of validation L2.

    python benchmarks/inference_options.py --checkpoint=RUNS/point/checkpoints/last/pretrained_model \
        --dataset_root=DATA/val --output_dir=outputs/benchmarks/inference_options

Each variant loads the same trained checkpoint with one option set (`inference_dtype=bfloat16`,
`inference_int8`, `compile_decode`) and runs `autotraces-eval` on the same validation samples at batch 1
(the live re-planning case): real generation, latency per trajectory, L2, and the paired L2 difference
against the float32 default with its recording-bootstrap interval.
"""

import json
from dataclasses import dataclass, field
from pathlib import Path

from lerobot_autotraces.cli import command, refuse
from lerobot_autotraces.eval.configuration_eval import DatasetRef, EvalConfig, PolicyRef
from lerobot_autotraces.eval.evaluate import evaluate
from lerobot_autotraces.eval.predictors import PolicyPredictor, load_policy_config

VARIANTS = {
    "float32": {},
    "bfloat16": {"inference_dtype": "bfloat16"},
    "int8": {"inference_int8": True},
    "compiled decode": {"compile_decode": True},
}


@dataclass
class InferenceOptionsConfig:
    # Trained AutoTraces checkpoint (a pretrained_model folder).
    checkpoint: str
    # Validation LeRobotDataset root (never a test split: these numbers choose a setting).
    dataset_root: str
    # Folder of each variant's autotraces-eval output and of options.json.
    output_dir: str = "outputs/benchmarks/inference_options"
    # Variants measured, by name (float32 first: the others are compared with it).
    variants: list[str] = field(default_factory=lambda: list(VARIANTS))
    # Horizons T asked for.
    horizons: list[int] = field(default_factory=lambda: [10])
    # Samples evaluated, spread evenly over the dataset.
    max_samples: int = 48


def run_variant(cfg: InferenceOptionsConfig, name: str) -> dict:
    config = load_policy_config(cfg.checkpoint)
    for key, value in VARIANTS[name].items():
        setattr(config, key, value)
    predictor = PolicyPredictor(cfg.checkpoint, config=config)
    out = Path(cfg.output_dir)
    eval_cfg = EvalConfig(
        policy=PolicyRef(cfg.checkpoint),
        dataset=DatasetRef(root=cfg.dataset_root, repo_id="local/val"),
        output_dir=str(out / name.replace(" ", "_")),
        horizons=list(cfg.horizons),
        batch_size=1,
        max_samples=cfg.max_samples,
        name=name,
        compare_to=None if name == "float32" else str(out / "float32"),
    )
    return evaluate(eval_cfg, predictor)


@command("inference_options")
def main(cfg: InferenceOptionsConfig) -> None:
    unknown = [name for name in cfg.variants if name not in VARIANTS]
    if unknown or cfg.variants[:1] != ["float32"]:
        refuse("inference_options", f"--variants must start with float32, from {list(VARIANTS)}")
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = {}
    for name in cfg.variants:
        print(f"{name}: evaluating {cfg.max_samples} validation samples at batch 1", flush=True)
        summary[name] = run_variant(cfg, name)
        (out / "options.json").write_text(json.dumps(summary, indent=2))
    print(f"Written to {out / 'options.json'}")


if __name__ == "__main__":
    main()
