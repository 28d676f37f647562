"""What the input-sensitivity pass costs a trained checkpoint, with its withheld copies stacked into one call
per batch (the default for a batch-independent method) and with one call per variant (what a sampler gets).

    python benchmarks/sensitivity_pass.py --policy_path=RUNS/point/checkpoints/last/pretrained_model \
        --dataset_root=DATA/val --output_dir=outputs/benchmarks/sensitivity_pass

Three `autotraces-eval` runs of the same samples: without the pass, stacked, one call per variant; the pass
costs the difference to the first. Also says how far the two passes' displacements differ (they should
not, beyond float noise). Writes OUTPUT_DIR/sensitivity_pass.json.
"""

import json
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path

from lerobot_autotraces.cli import command
from lerobot_autotraces.eval.configuration_eval import DatasetRef, EvalConfig, PolicyRef
from lerobot_autotraces.eval.evaluate import evaluate
from lerobot_autotraces.eval.predictors import PolicyPredictor
from lerobot_autotraces.eval.sensitivity import WITHHELD_INPUTS
from lerobot_autotraces.utils.jsonl_log import write_atomic


@dataclass
class SensitivityPassConfig:
    # Trained checkpoint (a pretrained_model folder).
    policy_path: str
    # LeRobotDataset root of the evaluated samples.
    dataset_root: str
    # Samples evaluated, and all of them measured for sensitivity.
    samples: int = 8
    # The evaluation's batch size (the stacked pass fits a batch and its copies in it).
    batch_size: int = 32
    # Horizons T.
    horizons: list[int] = field(default_factory=lambda: [5, 8, 10])
    # Folder of the three evaluations and sensitivity_pass.json.
    output_dir: str = "outputs/benchmarks/sensitivity_pass"


def _timed(
    cfg: SensitivityPassConfig, name: str, sensitivity_samples: int, stacked: bool
) -> tuple[float, dict]:
    predictor = PolicyPredictor(cfg.policy_path)
    predictor.batch_independent = predictor.batch_independent and stacked
    eval_cfg = EvalConfig(
        policy=PolicyRef(path=cfg.policy_path),
        dataset=DatasetRef(root=cfg.dataset_root),
        output_dir=str(Path(cfg.output_dir) / name),
        max_samples=cfg.samples,
        sensitivity_samples=sensitivity_samples,
        batch_size=cfg.batch_size,
        horizons=cfg.horizons,
        bootstrap_resamples=0,
    )
    start = time.perf_counter()
    metrics = evaluate(eval_cfg, predictor=predictor)
    return time.perf_counter() - start, metrics


@command("sensitivity_pass", bad_input=(ValueError,))
def main(cfg: SensitivityPassConfig) -> None:
    runs = {
        "no_pass": _timed(cfg, "no_pass", 0, stacked=True),
        "stacked": _timed(cfg, "stacked", cfg.samples, stacked=True),
        "one_call_per_variant": _timed(cfg, "one_call_per_variant", cfg.samples, stacked=False),
    }
    base = runs["no_pass"][0]
    stacked, separate = (runs[k][1]["sensitivity"]["horizons"] for k in ("stacked", "one_call_per_variant"))
    largest_difference = max(
        abs(stacked[h][part]["displacement"] - separate[h][part]["displacement"])
        for h in stacked
        for part in WITHHELD_INPUTS
        if stacked[h][part] is not None
    )
    result = {
        "settings": {**vars(cfg), "machine": platform.processor() or platform.machine()},
        "seconds": {name: round(seconds, 1) for name, (seconds, _) in runs.items()},
        "pass_seconds": {
            name: round(runs[name][0] - base, 1) for name in ("stacked", "one_call_per_variant")
        },
        "largest_displacement_difference_m": largest_difference,
        "displacement_m": {
            h: {part: (stacked[h][part] or {}).get("displacement") for part in WITHHELD_INPUTS}
            for h in stacked
        },
    }
    write_atomic(Path(cfg.output_dir) / "sensitivity_pass.json", json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
