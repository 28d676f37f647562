"""Validation learning curves of a suite's trained methods: open loop (L2 and spread) and closed loop
(success on validation seeds) at every checkpoint a run saved."""

from pathlib import Path

from .closed_loop_suite import closed_loop_learning_curve
from .configuration_suite import BenchmarkConfig, MethodSpec
from .evaluation_cache import evaluate_once, evaluation_key
from .suite_layout import closed_loop_curve_root, curves_root
from .training_runs import samples_seen, saved_checkpoints


def learning_curve(method: MethodSpec, run_dir: Path, cfg: BenchmarkConfig) -> list[dict]:
    """Validation L2 at `learning_curve_horizon` of every checkpoint the run saved, and the spread of its
    predictions there over the truth's (a curve whose L2 falls while the spread stays near 0 is learning
    the mean path)."""
    if cfg.validation_dataset is None:
        raise ValueError(
            f"{method.name} asks for a learning curve but the suite names no validation_dataset."
        )
    points = []
    for step, checkpoint in saved_checkpoints(run_dir):
        out = curves_root(cfg) / method.name / f"{step:06d}"
        key = evaluation_key(
            checkpoint,
            None,
            cfg.validation_dataset,
            [cfg.learning_curve_horizon],
            cfg.learning_curve_samples,
            method.eval_policy_overrides,
            sensitivity_samples=0,  # a learning curve's points need L2 only
        )
        metrics = evaluate_once(
            f"{method.name}@{step}", None, key, cfg.validation_dataset, out, cfg, root=curves_root(cfg)
        )
        row = metrics["horizons"][str(cfg.learning_curve_horizon)]
        spread = metrics.get("spread", {}).get(str(cfg.learning_curve_horizon), {})
        points.append(
            {
                "step": step,
                "samples": samples_seen(step, checkpoint),
                "L2": row["L2"],
                "L2_ci": row.get("L2_ci"),
                "IEAcc": row["IEAcc"],
                "spread_ratio": spread.get("ratio"),
            }
        )
    return points


def closed_loop_curve(method: MethodSpec, run_dir: Path, cfg: BenchmarkConfig) -> list[dict]:
    """Closed-loop success on the validation seeds of the learning-curve families at every checkpoint the
    run saved (the checkpoints of the open-loop learning curve)."""
    checkpoints = [(step, path, samples_seen(step, path)) for step, path in saved_checkpoints(run_dir)]
    return closed_loop_learning_curve(
        cfg.closed_loop,
        method.name,
        checkpoints,
        cfg.closed_loop_families(),
        closed_loop_curve_root(cfg, method.name),
        cfg,
        method.eval_policy_overrides,
    )
