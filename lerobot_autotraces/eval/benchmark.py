"""`autotraces-benchmark`: train (stock lerobot-train) or load every method of a suite, evaluate all on
the same test split(s), and write one combined table and the plots per test set.

    autotraces-benchmark --config_path=configs/benchmark/NAME.yaml

Finished trainings (a `last` checkpoint at the configured step) and complete evaluations are skipped on
rerun; an interrupted training resumes from its last checkpoint, so a suite resumes where it stopped.
Cross-scene suites are test sets from other datasets.
"""

import json
import logging
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import draccus
import numpy as np
from lerobot.configs.train import TRAIN_CONFIG_NAME
from lerobot.datasets import LeRobotDataset
from lerobot.utils.constants import TRAINING_STEP

from ..dataset_contract import read_navigation_metadata
from .evaluate import DatasetRef, EvalConfig, PolicyRef, evaluate
from .plots import plot_cases, plot_l2_against_horizon
from .predictors import PolicyPredictor, Predictor
from .report import write_tables

logger = logging.getLogger(__name__)


@dataclass
class DatasetSpec:
    # Short name used in tables and folder names.
    name: str
    # Root of the LeRobotDataset.
    root: str
    # Repository id (any string for a local dataset).
    repo_id: str = "local/dataset"


@dataclass
class MethodSpec:
    # Name shown in tables and plots.
    name: str
    # A built-in baseline (constant_velocity, goal_line): nothing to train.
    baseline: str | None = None
    # An existing checkpoint (directory or hub id): nothing to train.
    checkpoint: str | None = None
    # Arguments for stock lerobot-train (e.g. --policy.type=act ...); dataset and output are added.
    train_args: list[str] = field(default_factory=list)


@dataclass
class BenchmarkConfig:
    # Suite name.
    name: str = "benchmark"
    # Dataset every trained method learns from.
    train_dataset: DatasetSpec | None = None
    # Test sets every method is evaluated on (cross-scene suites list other datasets here).
    test_datasets: list[DatasetSpec] = field(default_factory=list)
    # Methods of the suite.
    methods: list[MethodSpec] = field(default_factory=list)
    # Where runs, evaluations and the combined report go.
    output_dir: str = "outputs/benchmark"
    # Horizons T.
    horizons: list[int] = field(default_factory=lambda: [5, 8, 10])
    # Evaluate at most this many samples per test set (None = all).
    max_samples: int | None = None
    # Evaluation batch size.
    batch_size: int = 8
    # Torch device for evaluation.
    device: str = "cpu"
    # Let checkpoints' backbones run their own modelling code when evaluated (never read from a checkpoint).
    trust_remote_code: bool = False


def _checkpoint(run_dir: Path) -> Path:
    return run_dir / "checkpoints" / "last" / "pretrained_model"


def _saved_step(run_dir: Path) -> int | None:
    """The step of the run's last complete checkpoint (LeRobot's training_state), None when there is none."""
    state = run_dir / "checkpoints" / "last" / "training_state" / TRAINING_STEP
    if not (state.is_file() and (_checkpoint(run_dir) / "model.safetensors").is_file()):
        return None
    try:
        return int(json.loads(state.read_text())["step"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _configured_steps(method: MethodSpec, run_dir: Path) -> int:
    """`--steps=N` of the suite, else the steps the run's own train_config.json was started with."""
    for arg in method.train_args:
        if arg.startswith("--steps="):
            return int(arg.split("=", 1)[1])
    train_config = _checkpoint(run_dir) / TRAIN_CONFIG_NAME
    return int(json.loads(train_config.read_text())["steps"])


def _run_lerobot_train(method: MethodSpec, args: list[str], log: Path) -> None:
    command = [str(Path(sys.executable).parent / "lerobot-train"), *args]
    logger.info("%s: %s", method.name, " ".join(command))
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "a") as out:
        result = subprocess.run(command, stdout=out, stderr=subprocess.STDOUT, env=dict(os.environ))
    if result.returncode != 0:
        raise RuntimeError(f"Training {method.name} failed (exit {result.returncode}); see {log}.")


def train_method(method: MethodSpec, train: DatasetSpec, run_dir: Path) -> Path:
    """Run stock lerobot-train for one method until its last checkpoint is at the configured step.

    A finished run is reused; an interrupted one resumes from its last complete checkpoint (LeRobot's
    `--resume`), or starts afresh when it saved none.
    """
    log = run_dir.parent / f"{run_dir.name}.log"
    step = _saved_step(run_dir)
    if step is not None:
        target = _configured_steps(method, run_dir)
        if step >= target:
            logger.info("%s: using the finished run in %s (step %d)", method.name, run_dir, step)
            return _checkpoint(run_dir)
        logger.info("%s: resuming the run in %s at step %d of %d", method.name, run_dir, step, target)
        train_config = _checkpoint(run_dir) / TRAIN_CONFIG_NAME
        _run_lerobot_train(
            method, [f"--config_path={train_config}", "--resume=true", f"--steps={target}"], log
        )
    else:
        if run_dir.exists():
            # Killed before its first checkpoint: lerobot-train refuses an existing output dir.
            logger.info("%s: removing the run in %s, which saved no checkpoint", method.name, run_dir)
            shutil.rmtree(run_dir)
        log.unlink(missing_ok=True)
        args = [
            *method.train_args,
            f"--dataset.repo_id={train.repo_id}",
            f"--dataset.root={train.root}",
            f"--output_dir={run_dir}",
        ]
        _run_lerobot_train(method, args, log)
        target = _configured_steps(method, run_dir) if _saved_step(run_dir) is not None else None
    step = _saved_step(run_dir)
    if step is None or target is None or step < target:
        raise RuntimeError(
            f"Training {method.name} exited but its last checkpoint is at step {step}, not {target}; "
            f"see {log}."
        )
    return _checkpoint(run_dir)


def _finished_evaluation(out: Path, horizons: list[int]) -> dict | None:
    """The metrics of a complete evaluation (every horizon asked, predictions saved), else None."""
    try:
        metrics = json.loads((out / "metrics.json").read_text())
    except (OSError, ValueError):
        return None
    if not (out / "predictions.npz").is_file():
        return None
    if not isinstance(metrics, dict) or not {str(h) for h in horizons} <= set(metrics.get("horizons", {})):
        return None
    return metrics


def evaluate_method(
    method: MethodSpec, checkpoint: Path | None, tests: list[DatasetSpec], cfg: BenchmarkConfig
) -> list[dict]:
    """Evaluate one method on each test set whose metrics.json is missing, loading its model once."""
    predictor: Predictor | None = None
    results = []
    for test in tests:
        out = Path(cfg.output_dir) / "eval" / test.name / method.name
        finished = _finished_evaluation(out, cfg.horizons)
        if finished is not None:
            results.append(finished)
            continue
        if out.exists():
            logger.info("%s: re-running the incomplete evaluation in %s", method.name, out)
            shutil.rmtree(out)
        if predictor is None and checkpoint is not None:
            predictor = PolicyPredictor(checkpoint, cfg.device, cfg.trust_remote_code)
        eval_cfg = EvalConfig(
            policy=PolicyRef(path=str(checkpoint) if checkpoint else None),
            baseline=method.baseline,
            dataset=DatasetRef(root=test.root, repo_id=test.repo_id),
            output_dir=str(out),
            horizons=list(cfg.horizons),
            max_samples=cfg.max_samples,
            batch_size=cfg.batch_size,
            device=cfg.device,
            name=method.name,
        )
        results.append(evaluate(eval_cfg, predictor))
    return results


def run_benchmark(cfg: BenchmarkConfig) -> dict[str, list[dict]]:
    """Train or load, evaluate, and write OUT/<test>/report.md + plots; returns metrics per test set."""
    if not cfg.methods or not cfg.test_datasets:
        raise ValueError("A benchmark needs at least one method and one test dataset.")
    checkpoints: dict[str, Path | None] = {}
    for method in cfg.methods:
        if method.baseline or method.checkpoint:
            checkpoints[method.name] = Path(method.checkpoint) if method.checkpoint else None
            continue
        if cfg.train_dataset is None:
            raise ValueError(f"Method {method.name} needs training but the suite names no train_dataset.")
        checkpoints[method.name] = train_method(
            method, cfg.train_dataset, Path(cfg.output_dir) / "runs" / method.name
        )
    per_method = [evaluate_method(m, checkpoints[m.name], cfg.test_datasets, cfg) for m in cfg.methods]
    results: dict[str, list[dict]] = {}
    for t, test in enumerate(cfg.test_datasets):
        results[test.name] = [rows[t] for rows in per_method]
        out = Path(cfg.output_dir) / test.name
        out.mkdir(parents=True, exist_ok=True)
        write_tables(results[test.name], out)
        plot_l2_against_horizon(results[test.name], out / "l2_vs_horizon.png")
        predictions = {
            m.name: dict(np.load(Path(cfg.output_dir) / "eval" / test.name / m.name / "predictions.npz"))
            for m in cfg.methods
        }
        reference = next(iter(predictions.values()))
        for name, arrays in predictions.items():
            if not np.array_equal(arrays["index"], reference["index"]):
                raise RuntimeError(
                    f"{name} was evaluated on other samples of {test.name}; delete its eval folder."
                )
        camera = (read_navigation_metadata(test.root) or {}).get("camera")
        dataset = LeRobotDataset(test.repo_id, root=test.root) if camera else None
        plot_cases(
            predictions, reference, list(cfg.horizons), out / "cases.png", camera=camera, dataset=dataset
        )
    (Path(cfg.output_dir) / "benchmark.json").write_text(json.dumps(results, indent=2))
    return results


@draccus.wrap()
def main(cfg: BenchmarkConfig) -> None:
    logging.basicConfig(level=logging.INFO)
    results = run_benchmark(cfg)
    for test, rows in results.items():
        logger.info(
            "%s: %s",
            test,
            ", ".join(f"{r['policy']} L2@10={r['horizons'].get('10', {}).get('L2')}" for r in rows),
        )


if __name__ == "__main__":
    main()
