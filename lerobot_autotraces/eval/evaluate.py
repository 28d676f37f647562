"""`autotraces-eval`: open-loop evaluation of one method on every sample of a test dataset.

    autotraces-eval --policy.path=CKPT --dataset.root=TEST --output_dir=OUT
    autotraces-eval --baseline=constant_velocity --dataset.root=TEST --output_dir=OUT

Writes OUT/metrics.json, OUT/metrics.md, OUT/metrics.csv, OUT/predictions.npz and plots.
"""

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import draccus
import numpy as np
import torch
from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.utils.collate import lerobot_collate_fn
from tqdm import tqdm

from ..dataset_contract import read_navigation_metadata
from ..geometry import compose_actions, split_state
from .metrics import HorizonAccumulator, percentile_ms
from .plots import plot_cases, plot_l2_against_horizon
from .predictors import Predictor, make_predictor
from .report import write_tables

logger = logging.getLogger(__name__)

DEFAULT_HORIZONS = (5, 8, 10)
LONG_HORIZONS = (12, 15, 18, 20)


@dataclass
class PolicyRef:
    # Checkpoint directory or hub id of any LeRobot policy (with its processors).
    path: str | None = None


@dataclass
class DatasetRef:
    # Root of the test LeRobotDataset.
    root: str = ""
    # Repository id (any string for a local dataset).
    repo_id: str = "local/test"


@dataclass
class EvalConfig:
    policy: PolicyRef = field(default_factory=PolicyRef)
    dataset: DatasetRef = field(default_factory=DatasetRef)
    # Folder for metrics, tables, predictions and plots.
    output_dir: str = "outputs/eval"
    # Built-in baseline instead of a checkpoint: constant_velocity or goal_line.
    baseline: str | None = None
    # Horizons T to evaluate.
    horizons: list[int] = field(default_factory=lambda: list(DEFAULT_HORIZONS))
    # Add the long horizons 12, 15, 18, 20.
    long: bool = False
    # Samples per batch.
    batch_size: int = 8
    # Evaluate at most this many samples (None = all), spread evenly over the dataset.
    max_samples: int | None = None
    # Torch device.
    device: str = "cpu"
    # Dataloader workers.
    num_workers: int = 0
    # Name shown in tables and plots (default: the policy type or baseline).
    name: str | None = None

    @property
    def all_horizons(self) -> list[int]:
        return sorted(set(self.horizons) | (set(LONG_HORIZONS) if self.long else set()))


def _delta_timestamps(predictor: Predictor, meta: LeRobotDatasetMetadata, horizon: int) -> dict:
    """Observation windows the method reads, plus `horizon` future actions for the ground truth."""
    timestamps = {}
    if predictor.observation_delta_indices is not None:
        for key in (k for k in meta.features if k.startswith("observation.")):
            timestamps[key] = [d / meta.fps for d in predictor.observation_delta_indices]
    timestamps["action"] = [k / meta.fps for k in range(horizon)]
    return timestamps


def _history_length(meta: LeRobotDatasetMetadata) -> int:
    return meta.features["observation.state"]["shape"][0] // 2 - 1


def evaluate(cfg: EvalConfig, predictor: Predictor | None = None) -> dict:
    """Run the evaluation and write every output; returns the metrics.json content.

    `predictor` reuses a loaded model (a suite evaluates one checkpoint on several test sets).
    """
    if not cfg.dataset.root:
        raise ValueError("--dataset.root=TEST_DATASET is required.")
    meta = LeRobotDatasetMetadata(cfg.dataset.repo_id, root=cfg.dataset.root)
    if "observation.state" not in meta.features or "action" not in meta.features:
        raise ValueError(f"{cfg.dataset.root} is not in the AutoTraces dataset contract (state and action).")
    history_length = _history_length(meta)
    if predictor is None:
        predictor = make_predictor(cfg.policy.path, cfg.baseline, history_length, cfg.device)
    name = cfg.name or predictor.name
    horizons = cfg.all_horizons
    dataset = LeRobotDataset(
        cfg.dataset.repo_id,
        root=cfg.dataset.root,
        delta_timestamps=_delta_timestamps(predictor, meta, max(horizons)),
    )
    indices = np.arange(len(dataset))
    if cfg.max_samples is not None and cfg.max_samples < len(indices):
        indices = np.linspace(0, len(dataset) - 1, cfg.max_samples).round().astype(int)
    loader = torch.utils.data.DataLoader(
        torch.utils.data.Subset(dataset, indices.tolist()),
        batch_size=cfg.batch_size,
        num_workers=cfg.num_workers,
        collate_fn=lerobot_collate_fn,
    )
    accumulators = {h: HorizonAccumulator(h) for h in horizons}
    saved: dict[str, list[np.ndarray]] = {"index": [], "history": [], "goal": [], "truth": [], "valid": []}
    saved.update({f"pred_{h}": [] for h in horizons} | {f"executed_{h}": [] for h in horizons})
    latencies: list[float] = []
    predict_seconds, trajectories = 0.0, 0
    for batch in tqdm(loader, desc=f"eval {name}"):
        truth = compose_actions(batch["action"].float())[..., :2].numpy()
        valid = (~batch["action_is_pad"].bool()).long().cumprod(dim=1).sum(dim=1).numpy()
        observation = {
            k: v for k, v in batch.items() if k.startswith("observation.") and not k.endswith("_is_pad")
        }
        observation["task"] = batch.get("task")
        start = time.perf_counter()
        predictions = predictor.predict(observation, horizons)
        elapsed = time.perf_counter() - start
        size, calls = truth.shape[0], predictor.calls_per_batch(horizons)
        latencies.extend([elapsed / (size * calls)] * size)
        predict_seconds += elapsed
        trajectories += size * calls
        for h, prediction in predictions.items():
            full = valid >= h
            if full.any():
                accumulators[h].add(
                    prediction.waypoints[full],
                    truth[full],
                    prediction.executed[full],
                    prediction.tokens[full],
                )
            padded = np.full((size, max(horizons), 2), np.nan)
            padded[:, :h] = prediction.waypoints
            saved[f"pred_{h}"].append(padded)
            saved[f"executed_{h}"].append(prediction.executed)
        state = batch["observation.state"].float()
        state = state[:, -1] if state.dim() == 3 else state
        history, goal = split_state(state, history_length)
        saved["history"].append(history.numpy())
        saved["goal"].append(goal.numpy())
        saved["truth"].append(truth)
        saved["valid"].append(valid)
        saved["index"].append(batch["index"].numpy())

    metrics = {
        "policy": name,
        "dataset": str(cfg.dataset.root),
        "horizons": {str(h): accumulators[h].summary() for h in horizons},
        "latency_ms": {"p50": percentile_ms(latencies, 50), "p95": percentile_ms(latencies, 95)},
        "throughput_trajectories_per_s": trajectories / predict_seconds if predict_seconds else 0.0,
        "generates_tokens": predictor.generates_tokens,
        "device": cfg.device,
    }
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    write_tables([metrics], out)
    arrays = {k: np.concatenate(v) for k, v in saved.items()}
    np.savez_compressed(out / "predictions.npz", **arrays)
    camera = (read_navigation_metadata(cfg.dataset.root) or {}).get("camera")
    plot_cases({name: arrays}, arrays, horizons, out / "cases.png", camera=camera, dataset=dataset)
    plot_l2_against_horizon([metrics], out / "l2_vs_horizon.png")
    logger.info("Wrote %s", out / "metrics.json")
    return metrics


@draccus.wrap()
def main(cfg: EvalConfig) -> None:
    logging.basicConfig(level=logging.INFO)
    metrics = evaluate(cfg)
    for h, row in metrics["horizons"].items():
        logger.info("T=%s  L2=%s  L1=%s  IEAcc=%s  n=%d", h, row["L2"], row["L1"], row["IEAcc"], row["n"])


if __name__ == "__main__":
    main()
