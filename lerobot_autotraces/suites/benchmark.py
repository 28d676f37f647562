"""`autotraces-benchmark`: train (stock lerobot-train) or load every method of a suite, evaluate all on
the same test split(s), check the paper's orderings with paired intervals, and write one combined table
and the plots per test set.

    autotraces-benchmark --config_path=configs/benchmark/NAME.yaml

A suite may build its own data from the synthetic world (`synthetic:`), run its methods in closed loop
(`closed_loop:`, seeded episodes of the social-navigation environment on every trained family and the
held-out one, on seeds no recording was made with), chain trainings (`{checkpoint:NAME}` in train_args
names an earlier method's last checkpoint), keep a method as a training stage only (`evaluate: false`)
and draw validation learning curves (`learning_curve: true`; open loop, and closed loop on validation
seeds with `closed_loop.learning_curve_episodes`).
Finished trainings (a `last` checkpoint at the configured step) and complete evaluations are skipped on
rerun; an interrupted training resumes from its last checkpoint, so a suite resumes where it stopped, and
OUT/wall_clock.md sums each phase's wall-clock over every rerun.
Names become folder names, so the suite's, its methods' and its test sets' must be names (letters, digits,
`-`, `_`, `.`, not starting with a dot), unique; they, the claims and the closed-loop section are checked
before any data is built or any training starts, and a rerun removes only folders under output_dir that
the suite writes (`owned_paths.remove_owned`), never a symbolic link.
"""

import json
import logging
from pathlib import Path

import numpy as np
from lerobot.datasets import LeRobotDataset

from ..camera import CameraModel
from ..ceilings.ceiling_fit import SavedCeiling, load_ceiling
from ..ceilings.state_ceiling import ceiling_predictor
from ..cli import command
from ..dataset_contract import read_navigation_metadata
from ..eval.configuration_eval import DatasetRef
from ..eval.plots import plot_cases, plot_l2_against_horizon, plot_learning_curves
from ..eval.predictors import PolicyPredictor, Predictor
from ..eval.report import write_tables
from ..utils.compute_kernels import compute_kernels
from ..utils.jsonl_log import write_atomic
from ..world.synthetic_data import prepare_synthetic_data
from .claims import check_claim, claims_table
from .closed_loop_suite import run_closed_loop
from .configuration_suite import BenchmarkConfig, DatasetSpec, MethodSpec
from .evaluation_cache import evaluation_key, reusable_evaluation, run_evaluation
from .fitted_ceilings import CEILINGS, ceiling_data, fitted_ceiling
from .initial_policies import train_from_initial_policy
from .learning_curves import closed_loop_curve, learning_curve
from .suite_checks import check_suite
from .suite_layout import closed_loop_root, eval_root, is_trained, runs_root
from .training_runs import resolve_checkpoint_refs, train_method
from .wall_clock import WallClock

logger = logging.getLogger(__name__)


def use_synthetic_data(cfg: BenchmarkConfig) -> None:
    """Build the suite's synthetic data and point its train, validation and test sets at it."""
    data = prepare_synthetic_data(cfg.synthetic, Path(cfg.output_dir), repo_prefix=cfg.name)
    cfg.train_dataset = cfg.train_dataset or DatasetSpec("train", str(data.train), f"{cfg.name}/train")
    cfg.validation_dataset = cfg.validation_dataset or DatasetSpec("val", str(data.val), f"{cfg.name}/val")
    if not cfg.test_datasets:
        cfg.test_datasets = [
            DatasetSpec("held_out_split", str(data.test), f"{cfg.name}/test"),
            DatasetSpec("held_out_scene", str(data.held_out_scene), f"{cfg.name}/held_out_test"),
        ]


def evaluate_method(
    method: MethodSpec, checkpoint: Path | None, tests: list[DatasetSpec], cfg: BenchmarkConfig
) -> list[dict]:
    """Evaluate one method on each test set whose evaluation is not complete, loading its model once."""
    predictor: Predictor | None = None
    horizons = list(method.horizons or cfg.horizons)
    overrides = method.eval_policy_overrides
    sensitivity = method.sensitivity_samples
    if sensitivity is None:
        sensitivity = cfg.sensitivity_samples
    fitted_on = ceiling_data(cfg) if method.baseline in CEILINGS else None
    ceiling: SavedCeiling | None = None
    results = []
    for test in tests:
        out = eval_root(cfg) / test.name / method.name
        key = evaluation_key(
            checkpoint, method.baseline, test, horizons, cfg.max_samples, overrides, sensitivity, fitted_on
        )
        finished = reusable_evaluation(out, key, method.name, eval_root(cfg))
        if finished is not None:
            results.append(finished)
            continue
        if predictor is None and checkpoint is not None:
            predictor = PolicyPredictor(checkpoint, cfg.device, cfg.trust_remote_code, overrides=overrides)
        if method.baseline in CEILINGS:  # the privileged one looks up each test set's frames
            ceiling = ceiling or load_ceiling(fitted_ceiling(method, cfg))
            predictor = ceiling_predictor(ceiling, DatasetRef(root=test.root, repo_id=test.repo_id))
        results.append(run_evaluation(method.name, predictor, key, test, out, cfg))
    return results


def _train_all(cfg: BenchmarkConfig, clock: WallClock) -> dict[str, Path | None]:
    checkpoints: dict[str, Path | None] = {}
    for method in cfg.methods:
        if not is_trained(method):
            checkpoints[method.name] = Path(method.checkpoint) if method.checkpoint else None
            continue
        if cfg.train_dataset is None:
            raise ValueError(f"Method {method.name} needs training but the suite names no train_dataset.")
        train_args = resolve_checkpoint_refs(method.train_args, checkpoints)
        data, run_dir = cfg.train_dataset, runs_root(cfg) / method.name
        with clock.phase(f"train {method.name}"):
            if method.world_pretrained_backbone:
                train_args = train_from_initial_policy(
                    method.name, train_args, data, cfg.world_resnet_pretraining, run_dir, runs_root(cfg)
                )
            checkpoints[method.name] = train_method(
                method.name, train_args, data.repo_id, data.root, run_dir, runs_root=runs_root(cfg)
            )
    return checkpoints


def _write_test_report(test: DatasetSpec, rows: list[dict], methods: list[MethodSpec], cfg: BenchmarkConfig):
    """OUT/<test>/: metrics tables, claims, L2-against-horizon and the cases figure."""
    out = Path(cfg.output_dir) / test.name
    out.mkdir(parents=True, exist_ok=True)
    write_tables(rows, out)
    eval_dir = eval_root(cfg) / test.name
    checked = [check_claim(claim, eval_dir) for claim in cfg.claims]
    if checked:
        text = (
            f"# Claims on {test.name}\n\nEach claim is a paired difference (first minus second method) on "
            "the same samples with a 95 % bootstrap interval over recordings: it holds only where the "
            "interval excludes zero.\n\n" + claims_table(checked) + "\n"
        )
        (out / "claims.md").write_text(text)
    plot_l2_against_horizon(rows, out / "l2_vs_horizon.png")
    predictions = {m.name: dict(np.load(eval_dir / m.name / "predictions.npz")) for m in methods}
    reference = next(iter(predictions.values()))
    for name, arrays in predictions.items():
        if not np.array_equal(arrays["index"], reference["index"]):
            raise RuntimeError(
                f"{name} was evaluated on other samples of {test.name}; delete its eval folder."
            )
    camera = CameraModel.from_navigation(read_navigation_metadata(test.root))
    dataset = LeRobotDataset(test.repo_id, root=test.root) if camera else None
    plot_cases(predictions, reference, list(cfg.horizons), out / "cases.png", camera=camera, dataset=dataset)
    return checked


def run_benchmark(cfg: BenchmarkConfig) -> dict[str, list[dict]]:
    """Train or load, evaluate, check claims, write OUT/<test>/ reports and OUT/benchmark.json.

    Returns the metrics of every evaluated method per test set. Each phase's wall-clock goes to
    OUT/wall_clock.jsonl as it ends, summed over reruns into OUT/wall_clock.md and `wall_clock`.
    """
    check_suite(cfg)
    clock = WallClock(Path(cfg.output_dir))
    if cfg.synthetic is not None:
        with clock.phase("data"):
            use_synthetic_data(cfg)
        check_suite(cfg)  # again with the test sets it added
    evaluated = [m for m in cfg.methods if m.evaluate]
    if not evaluated or not cfg.test_datasets:
        raise ValueError("A benchmark needs at least one evaluated method and one test dataset.")
    checkpoints = _train_all(cfg, clock)
    curves, closed_curves = {}, {}
    for m in cfg.methods:
        if m.learning_curve:
            with clock.phase(f"learning curve {m.name}"):
                curves[m.name] = learning_curve(m, runs_root(cfg) / m.name, cfg)
        if m.name in cfg.closed_loop_curve_methods():
            with clock.phase(f"closed-loop learning curve {m.name}"):
                closed_curves[m.name] = closed_loop_curve(m, runs_root(cfg) / m.name, cfg)
    if curves or closed_curves:
        plot_learning_curves(
            curves,
            cfg.learning_curve_horizon,
            Path(cfg.output_dir) / "learning_curve.png",
            closed_loop=closed_curves,
            closed_loop_tasks=cfg.closed_loop_families().curve_tasks if closed_curves else None,
        )
    per_method = []
    for m in evaluated:
        with clock.phase(f"evaluate {m.name}"):
            per_method.append(evaluate_method(m, checkpoints[m.name], cfg.test_datasets, cfg))
    results: dict[str, list[dict]] = {}
    claims: dict[str, list[dict]] = {}
    for t, test in enumerate(cfg.test_datasets):
        results[test.name] = [rows[t] for rows in per_method]
        claims[test.name] = _write_test_report(test, results[test.name], evaluated, cfg)
    summary = {"results": results, "claims": claims, "learning_curves": curves}
    if closed_curves:
        summary["closed_loop_learning_curves"] = closed_curves
    if cfg.closed_loop is not None:
        trained = {m.name: checkpoints[m.name] for m in evaluated}
        trained.update({m.name: fitted_ceiling(m, cfg) for m in evaluated if m.baseline in CEILINGS})
        families = cfg.closed_loop_families()
        closed = run_closed_loop(cfg.closed_loop, trained, closed_loop_root(cfg), cfg, families, clock)
        summary["closed_loop"] = closed
    summary["wall_clock"] = clock.write_report(cfg.name)
    summary["compute_kernels"] = compute_kernels()
    write_atomic(Path(cfg.output_dir) / "benchmark.json", json.dumps(summary, indent=2))
    return results


@command("autotraces-benchmark", bad_input=(ValueError,))
def main(cfg: BenchmarkConfig) -> None:
    results = run_benchmark(cfg)
    for test, rows in results.items():
        logger.info(
            "%s: %s",
            test,
            ", ".join(f"{r['policy']} L2@10={r['horizons'].get('10', {}).get('L2')}" for r in rows),
        )


if __name__ == "__main__":
    main()
