"""`autotraces-eval`: open-loop evaluation of one method on every sample of a test dataset.

    autotraces-eval --policy.path=CKPT --dataset.root=TEST --output_dir=OUT
    autotraces-eval --baseline=constant_velocity --dataset.root=TEST --output_dir=OUT [--compare_to=OTHER]
    autotraces-eval --policy.path=CKPT --closed_loop.task=office --closed_loop.episodes=20 --output_dir=OUT
    autotraces-eval --policy.path=CKPT --closed_loop.tasks=corridor,plaza,office --output_dir=OUT

Writes OUT/metrics.md, OUT/metrics.csv, OUT/predictions.npz and plots, then OUT/metrics.json last
(atomically): an OUT without metrics.json is an evaluation that did not finish. Every report shows, per T,
the spread of the predictions beside the truth's and how far they move when the camera, the history or the
goal is withheld (`--sensitivity_samples`), so a method that ignores an input is seen at once.
"""

import json
import logging
import time
from dataclasses import asdict
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import torch
from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.utils.collate import lerobot_collate_fn
from tqdm import tqdm

from ..camera import CameraModel
from ..checkpoints.checkpoint_files import CheckpointError
from ..cli import command
from ..configuration_autotraces import SETTING_RANGES
from ..dataset_contract import (
    ACTION_KEY,
    NAVIGATION_METADATA,
    STATE_KEY,
    EpisodeSourcesError,
    NavigationMetadataError,
    read_navigation_metadata,
)
from ..envs.social_nav_env import check_env_settings
from ..geometry import compose_actions, split_state
from ..utils.jsonl_log import write_atomic
from ..utils.setting_ranges import Range, check_fields, check_ranges
from ..world.scenes import FAMILIES
from .closed_loop import evaluate_closed_loop, evaluate_closed_loop_tasks
from .configuration_eval import (
    CLOSED_LOOP_RANGES,
    OPEN_LOOP_RANGES,
    SEED_LIMIT,
    EvalConfig,
)
from .dataset_checks import (
    check_method_history,
    dataset_history,
    goal_horizon_steps,
    read_columns,
    recording_clusters,
    refuse_non_finite,
)
from .metrics import (
    EvalError,
    HorizonAccumulator,
    compare_predictions,
    percentile_ms,
    prediction_spread,
    sample_errors,
)
from .plots import plot_cases, plot_l2_against_horizon
from .predictors import Predictor, expected_state, load_policy_config, make_predictor
from .report import write_tables
from .sensitivity import (
    NEUTRAL,
    SENSITIVITY_SEED,
    camera_keys,
    measure_sensitivity,
    sensitivity_batch_size,
)

logger = logging.getLogger(__name__)

METRICS_FILE = "metrics.json"


def _delta_timestamps(predictor: Predictor, meta: LeRobotDatasetMetadata, horizon: int) -> dict:
    """Observation windows the method reads, plus `horizon` future actions for the ground truth."""
    timestamps = {}
    if predictor.observation_delta_indices is not None:
        for key in (k for k in meta.features if k.startswith("observation.")):
            timestamps[key] = [d / meta.fps for d in predictor.observation_delta_indices]
    timestamps[ACTION_KEY] = [k / meta.fps for k in range(horizon)]
    return timestamps


def _compared_name(other: Path, out: Path) -> str:
    """The other method's name, refusing a folder whose evaluation is not complete."""
    if other.resolve() == out.resolve():
        raise EvalError(f"--compare_to={other} is this evaluation's own --output_dir.")
    if not (other / METRICS_FILE).is_file():
        raise EvalError(
            f"--compare_to={other} has no {METRICS_FILE}: that evaluation did not finish (or it is no "
            "autotraces-eval output folder)."
        )
    return str(json.loads((other / METRICS_FILE).read_text()).get("policy") or other.name)


def _check_same_samples(other: Path, frames: np.ndarray) -> None:
    """Refuse a comparison before running when the other evaluation covered other dataset frames."""
    with np.load(other / "predictions.npz") as arrays:
        theirs = arrays["index"] if "index" in arrays else None
    if theirs is None or theirs.size != frames.size or set(theirs.tolist()) != set(frames.tolist()):
        count = "unknown" if theirs is None else theirs.size
        raise EvalError(
            f"--compare_to={other} was evaluated on {count} samples and this run evaluates {frames.size} "
            "other or partly other ones; a paired comparison needs the same samples (same dataset and "
            "--max_samples)."
        )


def _batch_inputs(batch: dict, with_index: bool = False) -> tuple[np.ndarray, np.ndarray, dict]:
    """(truth (B, T_max, 2), real future steps (B,), observation): what a method is handed (with the frames'
    dataset `index` when it reads them), and scored on."""
    truth = compose_actions(batch[ACTION_KEY].float())[..., :2].numpy()
    valid = (~batch["action_is_pad"].bool()).long().cumprod(dim=1).sum(dim=1).numpy()
    observation = {
        k: v for k, v in batch.items() if k.startswith("observation.") and not k.endswith("_is_pad")
    }
    observation["task"] = batch.get("task")
    if with_index:
        observation["index"] = batch["index"]
    return truth, valid, observation


def _spread(arrays: dict[str, np.ndarray], horizons: list[int]) -> dict[str, dict]:
    """Per T: the spread of the predicted T-th waypoint beside the truth's, over samples with T real steps."""
    result = {}
    for h in horizons:
        full = arrays["valid"] >= h
        result[str(h)] = prediction_spread(arrays[f"pred_{h}"][full, h - 1], arrays["truth"][full, h - 1])
    return result


def check_output_dir(cfg: EvalConfig) -> None:
    """Refuse an --output_dir that is a file (or lies under one) before anything runs."""
    out = Path(cfg.output_dir)
    for folder in (out, *out.parents):
        if folder.exists():
            if not folder.is_dir():
                where = "" if folder == out else f" lies under {folder}, which"
                raise EvalError(f"--output_dir={out}{where} is a file, not a folder.")
            return


def check_options(cfg: EvalConfig) -> None:
    """Refuse, before anything is read or written, open-loop options no evaluation can run with."""
    check_output_dir(cfg)
    check_fields(cfg, OPEN_LOOP_RANGES, "--", EvalError)
    for horizon in cfg.horizons:
        check_ranges({"horizons": horizon}, {"horizons": SETTING_RANGES["max_horizon"]}, "--", EvalError)
    if not (isinstance(cfg.confidence, int | float) and 0 < cfg.confidence < 1):
        raise EvalError(f"--confidence={cfg.confidence!r}: give a level in (0, 1), e.g. 0.95.")


def check_closed_loop_options(cfg: EvalConfig) -> None:
    """Refuse, before any folder is made or policy loaded, closed-loop settings that cannot run: an unknown
    scene family, a seed no scene has, a time limit, an episode count or a batch out of range."""
    check_output_dir(cfg)
    loop, where = cfg.closed_loop, "--closed_loop."
    if loop.task is not None and loop.task not in FAMILIES:
        choices = ", ".join(FAMILIES)
        raise EvalError(f"{where}task={loop.task!r} is not a scene family; choose one of {choices}.")
    check_fields(loop, CLOSED_LOOP_RANGES, where, EvalError)
    seeds = Range(0, SEED_LIMIT - loop.episodes, whole=True)  # every episode's seed below the limit
    check_ranges({"seed": loop.seed}, {"seed": seeds}, where, EvalError)
    try:
        check_env_settings({"episode_time_s": loop.episode_time_s}, where=where)
    except ValueError as err:
        raise EvalError(str(err)) from None


def evaluate(cfg: EvalConfig, predictor: Predictor | None = None) -> dict:
    """Run the evaluation and write every output; returns the metrics.json content.

    `predictor` reuses a loaded model (a suite evaluates one checkpoint on several test sets). Inputs
    that would make the numbers meaningless raise EvalError before anything is written.
    """
    if not cfg.dataset.root:
        raise EvalError("--dataset.root=TEST_DATASET is required.")
    check_options(cfg)
    meta = LeRobotDatasetMetadata(cfg.dataset.repo_id, root=cfg.dataset.root)
    if STATE_KEY not in meta.features or ACTION_KEY not in meta.features:
        raise EvalError(f"{cfg.dataset.root} is not in the AutoTraces dataset contract (state and action).")
    navigation = read_navigation_metadata(cfg.dataset.root)
    history_length = dataset_history(meta, navigation, cfg.dataset.root)
    width = 2 * history_length + 2
    if predictor is None:
        config = None
        if cfg.policy.path is not None and cfg.baseline is None:
            config = load_policy_config(
                cfg.policy.path, cfg.device, cfg.trust_remote_code, cfg.policy_overrides
            )
            source = f"the checkpoint {cfg.policy.path}"
            check_method_history(source, expected_state(config), width, cfg.dataset.root)
        predictor = make_predictor(
            cfg.policy.path, cfg.baseline, history_length, cfg.device, cfg.trust_remote_code, config
        )
    method = (predictor.history_length, predictor.state_width)
    check_method_history(f"the method {predictor.name}", method, width, cfg.dataset.root)
    out = Path(cfg.output_dir)
    other_name = _compared_name(Path(cfg.compare_to), out) if cfg.compare_to else None
    name = cfg.name or predictor.name
    horizons = cfg.all_horizons
    goal_steps = goal_horizon_steps(navigation, meta.fps)
    if goal_steps is not None and goal_steps <= max(horizons):
        logger.warning(
            "The dataset's goal lies %d steps ahead (%s), not beyond the largest horizon T=%d: at T >= %d "
            "the goal is one of the targets, so copying it scores (see goal_in_targets).",
            goal_steps,
            NAVIGATION_METADATA,
            max(horizons),
            goal_steps,
        )
    dataset = LeRobotDataset(
        cfg.dataset.repo_id,
        root=cfg.dataset.root,
        delta_timestamps=_delta_timestamps(predictor, meta, max(horizons)),
    )
    indices = np.arange(len(dataset))
    if cfg.max_samples is not None and cfg.max_samples < len(indices):
        indices = np.linspace(0, len(dataset) - 1, cfg.max_samples).round().astype(int)
    columns = read_columns(dataset)
    refuse_non_finite(columns, indices, predictor.observation_delta_indices or [0], max(horizons))
    if cfg.compare_to:
        _check_same_samples(Path(cfg.compare_to), columns["index"][indices])
    cluster_of, cluster_kind, cluster_note = recording_clusters(
        cfg.dataset.root, columns["episode_index"][indices]
    )
    out.mkdir(parents=True, exist_ok=True)
    (out / METRICS_FILE).unlink(missing_ok=True)  # from an earlier run: these outputs are not it
    loader = torch.utils.data.DataLoader(
        torch.utils.data.Subset(dataset, indices.tolist()),
        batch_size=cfg.batch_size,
        num_workers=cfg.num_workers,
        collate_fn=lerobot_collate_fn,
    )
    accumulators = {h: HorizonAccumulator(h) for h in horizons}
    keys = ["index", "episode_index", "cluster", "history", "goal", "truth", "valid"]
    keys += [f"{kind}_{h}" for h in horizons for kind in ("pred", "executed", "L2", "L1", "FDE", "IEAcc")]
    saved: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    latencies: list[float] = []
    predict_seconds, trajectories = 0.0, 0
    for batch in tqdm(loader, desc=f"eval {name}"):
        truth, valid, observation = _batch_inputs(batch, predictor.reads_frame_index)
        state = batch[STATE_KEY].float()
        state = state[:, -1] if state.dim() == 3 else state
        history, goal = (part.numpy() for part in split_state(state, history_length))
        episodes = batch["episode_index"].numpy()
        clusters = np.array([cluster_of[int(e)] for e in episodes])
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
                    goal=goal[full],
                    clusters=clusters[full],
                )
            padded = np.full((size, max(horizons), 2), np.nan)
            padded[:, :h] = prediction.waypoints
            saved[f"pred_{h}"].append(padded)
            saved[f"executed_{h}"].append(prediction.executed)
            # Per-sample values for paired comparisons; NaN where the sample has fewer than T real steps.
            per_sample = sample_errors(prediction.waypoints, truth, h)
            per_sample["IEAcc"] = prediction.executed.astype(float)
            for metric, values in per_sample.items():
                saved[f"{metric}_{h}"].append(np.where(full, values, np.nan))
        saved["history"].append(history)
        saved["goal"].append(goal)
        saved["truth"].append(truth)
        saved["valid"].append(valid)
        saved["index"].append(batch["index"].numpy())
        saved["episode_index"].append(episodes)
        saved["cluster"].append(clusters)

    arrays = {k: np.concatenate(v) for k, v in saved.items()}
    sensitivity = _sensitivity(cfg, predictor, dataset, meta, indices, columns, history_length, name)
    bootstrap = cfg.bootstrap
    metrics = {
        "policy": name,
        "dataset": str(cfg.dataset.root),
        "horizons": {str(h): accumulators[h].summary(bootstrap) for h in horizons},
        "n_recordings": int(np.unique(arrays["cluster"]).size),
        "bootstrap": {
            **(asdict(bootstrap) if bootstrap else {"resamples": 0}),
            "cluster": cluster_kind,
            "cluster_note": cluster_note,
        },
        "goal_horizon_steps": goal_steps,
        "latency_ms": {"p50": percentile_ms(latencies, 50), "p95": percentile_ms(latencies, 95)},
        "throughput_trajectories_per_s": trajectories / predict_seconds if predict_seconds else 0.0,
        "generates_tokens": predictor.generates_tokens,
        "device": cfg.device,
        "policy_overrides": cfg.policy_overrides,
        "spread": _spread(arrays, horizons),
        "sensitivity": sensitivity,
    }
    if cfg.compare_to:
        metrics["comparison"] = {
            "against": other_name,
            "output_dir": str(cfg.compare_to),
            "horizons": compare_predictions(
                arrays, cfg.compare_to, names=(name, other_name), bootstrap=bootstrap
            ),
        }
    write_tables([metrics], out)
    np.savez_compressed(out / "predictions.npz", **arrays)
    camera = CameraModel.from_navigation(navigation)
    plot_cases({name: arrays}, arrays, horizons, out / "cases.png", camera=camera, dataset=dataset)
    plot_l2_against_horizon([metrics], out / "l2_vs_horizon.png")
    write_atomic(out / METRICS_FILE, json.dumps(metrics, indent=2))
    logger.info("Wrote %s", out / METRICS_FILE)
    return metrics


def _sensitivity(
    cfg: EvalConfig,
    predictor: Predictor,
    dataset: LeRobotDataset,
    meta: LeRobotDatasetMetadata,
    indices: np.ndarray,
    columns: dict[str, np.ndarray],
    history_length: int,
    name: str,
) -> dict[str, Any] | None:
    """metrics.json's `sensitivity`: `cfg.sensitivity_samples` of the evaluated samples, spread evenly,
    re-predicted with each input withheld (None when 0)."""
    count = min(cfg.sensitivity_samples, len(indices))
    if count == 0:
        return None
    subset = indices[np.unique(np.linspace(0, len(indices) - 1, count).round().astype(int))]
    goal = columns[STATE_KEY][subset, 2 * history_length : 2 * history_length + 2].mean(axis=0)
    cameras = camera_keys(meta.features)
    batch_size = sensitivity_batch_size(predictor, cfg.batch_size, history_length, bool(cameras))
    loader = torch.utils.data.DataLoader(
        torch.utils.data.Subset(dataset, subset.tolist()),
        batch_size=batch_size,
        num_workers=cfg.num_workers,
        collate_fn=lerobot_collate_fn,
    )
    horizons = measure_sensitivity(
        predictor,
        tqdm(loader, desc=f"sensitivity {name}"),
        cfg.all_horizons,
        history_length,
        cameras,
        goal,
        partial(_batch_inputs, with_index=predictor.reads_frame_index),
    )
    return {
        "samples": int(subset.size),
        "seed": SENSITIVITY_SEED,
        "neutral": {**NEUTRAL, "goal_value": [float(v) for v in goal]},
        "horizons": horizons,
    }


def _log_closed_loop(result: dict) -> None:
    where = f"{result['method']} on {result['task']}"
    for name, row in result["metrics"].items():
        logger.info("%s  %s = %s %s (n=%d)", where, name, row["mean"], row["ci"], row["n"])
    for name, diff in result.get("comparison", {}).get("metrics", {}).items():
        difference = diff["difference"] or 0.0
        logger.info("%s %s: %+.4f %s: %s", where, name, difference, diff["difference_ci"], diff["verdict"])


# Bad input met after the options are parsed: a dataset's navigation.json, a checkpoint's files.
BAD_INPUT = (EvalError, NavigationMetadataError, EpisodeSourcesError, CheckpointError)


@command("autotraces-eval", bad_input=BAD_INPUT)
def main(cfg: EvalConfig) -> None:
    if cfg.closed_loop is not None:
        check_closed_loop_options(cfg)
        if cfg.closed_loop.tasks is not None:
            for result in evaluate_closed_loop_tasks(cfg)["results"].values():
                _log_closed_loop(result)
        else:
            _log_closed_loop(evaluate_closed_loop(cfg))
        return
    log_open_loop(evaluate(cfg))


def log_open_loop(metrics: dict) -> None:
    """The open-loop report's headline: L2 per T, the spread, the input sensitivity, the comparison."""
    for h, row in metrics["horizons"].items():
        logger.info(
            "T=%s  L2=%s %s  L1=%s  IEAcc=%s  n=%d (%s recordings)",
            h,
            row["L2"],
            row["L2_ci"],
            row["L1"],
            row["IEAcc"],
            row["n"],
            row["n_recordings"],
        )
    for h, row in metrics["spread"].items():
        logger.info(
            "T=%s  spread of the T-th waypoint %s m (truth %s m), ratio %s",
            h,
            row["pred_std"],
            row["truth_std"],
            row["ratio"],
        )
    for h, row in (metrics["sensitivity"] or {}).get("horizons", {}).items():
        moved = ", ".join(
            f"{part} {'n/a' if row[part] is None else format(row[part]['displacement'], '.4f')} m"
            for part in ("camera", "history", "goal")
        )
        logger.info("T=%s  predictions move when withheld: %s (n=%d)", h, moved, row["n"])
    for h, row in metrics.get("comparison", {}).get("horizons", {}).items():
        for metric, diff in row.items():
            logger.info(
                "T=%s %s: %+.4f %s: %s",
                h,
                metric,
                diff["difference"] or 0.0,
                diff["difference_ci"],
                diff["verdict"],
            )


if __name__ == "__main__":
    main()
