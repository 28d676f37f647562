"""`autotraces-benchmark`: train (stock lerobot-train) or load every method of a suite, evaluate all on
the same test split(s), and write one combined table and the plots per test set.

    autotraces-benchmark --config_path=configs/benchmark/NAME.yaml

Finished trainings (a saved `last` checkpoint) and evaluations (a metrics.json) are skipped on rerun,
so an interrupted suite resumes where it stopped. Cross-scene suites are test sets from other datasets.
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
from lerobot.datasets import LeRobotDataset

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


def _checkpoint(run_dir: Path) -> Path:
    return run_dir / "checkpoints" / "last" / "pretrained_model"


def train_method(method: MethodSpec, train: DatasetSpec, run_dir: Path) -> Path:
    """Run stock lerobot-train for one method unless its last checkpoint already exists."""
    checkpoint = _checkpoint(run_dir)
    if (checkpoint / "config.json").is_file():
        logger.info("%s: using the finished run in %s", method.name, run_dir)
        return checkpoint
    if run_dir.exists():
        # An interrupted run: lerobot-train refuses an existing output dir, so start it afresh.
        logger.info("%s: removing the unfinished run in %s", method.name, run_dir)
        shutil.rmtree(run_dir)
    command = [
        str(Path(sys.executable).parent / "lerobot-train"),
        *method.train_args,
        f"--dataset.repo_id={train.repo_id}",
        f"--dataset.root={train.root}",
        f"--output_dir={run_dir}",
    ]
    logger.info("%s: %s", method.name, " ".join(command))
    log = run_dir.parent / f"{run_dir.name}.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "w") as out:
        result = subprocess.run(command, stdout=out, stderr=subprocess.STDOUT, env=dict(os.environ))
    if result.returncode != 0 or not (checkpoint / "config.json").is_file():
        raise RuntimeError(f"Training {method.name} failed (exit {result.returncode}); see {log}.")
    return checkpoint


def evaluate_method(
    method: MethodSpec, checkpoint: Path | None, tests: list[DatasetSpec], cfg: BenchmarkConfig
) -> list[dict]:
    """Evaluate one method on each test set whose metrics.json is missing, loading its model once."""
    predictor: Predictor | None = None
    results = []
    for test in tests:
        out = Path(cfg.output_dir) / "eval" / test.name / method.name
        if (out / "metrics.json").is_file():
            results.append(json.loads((out / "metrics.json").read_text()))
            continue
        if predictor is None and checkpoint is not None:
            predictor = PolicyPredictor(checkpoint, cfg.device)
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
