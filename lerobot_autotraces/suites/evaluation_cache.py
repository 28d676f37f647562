"""A suite's evaluations, each reused on rerun only when everything that decided its numbers is unchanged
(the key stored beside its metrics), else removed and computed again."""

import hashlib
import json
import logging
from pathlib import Path

from ..eval.configuration_eval import DatasetRef, EvalConfig, PolicyRef
from ..eval.evaluate import evaluate
from ..eval.predictors import Predictor
from ..utils.jsonl_log import write_atomic
from .configuration_suite import BenchmarkConfig, DatasetSpec
from .owned_paths import check_owned, remove_owned
from .suite_layout import eval_root

logger = logging.getLogger(__name__)

# Beside an evaluation's metrics.json: everything that decided its numbers, so a rerun reuses it only then.
EVALUATION_KEY = "evaluation_key.json"


def file_fingerprint(path: Path) -> list:
    stat = path.stat()
    return [path.name, stat.st_size, stat.st_mtime_ns]


def dataset_fingerprint(root: Path) -> str:
    """A digest of the dataset's metadata and of every data file's size and time: a rewrite changes it."""
    digest = hashlib.sha256()
    for file in sorted(p for p in root.rglob("*") if p.is_file()):
        digest.update(json.dumps([str(file.relative_to(root)), *file_fingerprint(file)[1:]]).encode())
    return digest.hexdigest()


def evaluation_key(
    checkpoint: Path | None, baseline: str | None, dataset: "DatasetSpec", horizons: list[int],
    max_samples: int | None, overrides: dict | None, sensitivity_samples: int | None,
    fitted_on: dict | None = None,
) -> dict:  # fmt: skip
    """What decides an evaluation's numbers: the method (checkpoint files or baseline, and for a fitted
    baseline the datasets it was fitted on), the dataset and its fingerprint, the samples, horizons and
    overrides."""
    weights = sorted(Path(checkpoint).glob("*.safetensors")) if checkpoint else []
    return {
        "checkpoint": str(Path(checkpoint).resolve()) if checkpoint else None,
        "checkpoint_files": [file_fingerprint(p) for p in weights],
        "baseline": baseline,
        "dataset_root": str(Path(dataset.root).resolve()),
        "dataset_fingerprint": dataset_fingerprint(Path(dataset.root)),
        "max_samples": max_samples,
        "horizons": sorted(int(h) for h in horizons),
        "policy_overrides": dict(overrides or {}),
        "sensitivity_samples": sensitivity_samples,
        "fitted_on": fitted_on,
    }


def finished_evaluation(out: Path, key: dict, name: str) -> dict | None:
    """The metrics of a complete evaluation made with exactly `key`, else None (the log says why)."""
    try:
        metrics = json.loads((out / "metrics.json").read_text())
        stored = json.loads((out / EVALUATION_KEY).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(metrics, dict) or not (out / "predictions.npz").is_file():
        return None
    if not {str(h) for h in key["horizons"]} <= set(metrics.get("horizons", {})):
        logger.info("%s: evaluating again, the stored metrics lack a horizon asked for", name)
        return None
    differ = sorted(k for k in key if not isinstance(stored, dict) or stored.get(k) != key[k])
    if differ:
        logger.info("%s: evaluating again, the stored evaluation differs in %s", name, ", ".join(differ))
        return None
    return metrics


def reusable_evaluation(out: Path, key: dict, name: str, root: Path) -> dict | None:
    """The metrics stored in `out` if they were made with exactly `key`; else None, and what an earlier,
    incomplete or different evaluation left there is removed (only if `out` lies inside `root`)."""
    check_owned(out, root)
    finished = finished_evaluation(out, key, name)
    if finished is None and out.exists():
        logger.info("%s: re-running the evaluation in %s", name, out)
        remove_owned(out, root)
    return finished


def evaluate_once(
    name: str,
    predictor: Predictor | None,
    key: dict,
    dataset: DatasetSpec,
    out: Path,
    cfg: BenchmarkConfig,
    root: Path | None = None,
) -> dict:
    """The metrics of the evaluation `key` (`evaluation_key`) describes: reused when complete, else
    computed into `out` (inside `root`, default the suite's eval/)."""
    finished = reusable_evaluation(out, key, name, eval_root(cfg) if root is None else root)
    return finished if finished is not None else run_evaluation(name, predictor, key, dataset, out, cfg)


def run_evaluation(
    name: str, predictor: Predictor | None, key: dict, dataset: DatasetSpec, out: Path, cfg: BenchmarkConfig
) -> dict:
    """Evaluate `key` into `out` (which holds nothing yet) and store the key beside its metrics."""
    eval_cfg = EvalConfig(
        policy=PolicyRef(path=key["checkpoint"]),
        baseline=None if key["fitted_on"] else key["baseline"],
        dataset=DatasetRef(root=dataset.root, repo_id=dataset.repo_id),
        output_dir=str(out),
        horizons=list(key["horizons"]),
        max_samples=key["max_samples"],
        batch_size=cfg.batch_size,
        device=cfg.device,
        name=name,
        trust_remote_code=cfg.trust_remote_code,
        policy_overrides=dict(key["policy_overrides"]),
    )
    if key["sensitivity_samples"] is not None:
        eval_cfg.sensitivity_samples = key["sensitivity_samples"]
    metrics = evaluate(eval_cfg, predictor)
    write_atomic(out / EVALUATION_KEY, json.dumps(key, indent=2) + "\n")
    return metrics
