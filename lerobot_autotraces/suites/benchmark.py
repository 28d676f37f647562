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
rerun; an interrupted training resumes from its last checkpoint, so a suite resumes where it stopped.
Names become folder names, so the suite's, its methods' and its test sets' must be names (letters, digits,
`-`, `_`, `.`, not starting with a dot), unique; they, the claims and the closed-loop section are checked
before any data is built or any training starts, and a rerun removes only folders under output_dir that
the suite writes (`owned_paths.remove_owned`), never a symbolic link.
"""

import hashlib
import json
import logging
from pathlib import Path

import numpy as np
from lerobot.datasets import LeRobotDataset

from ..camera import CameraModel
from ..ceilings.ceiling_fit import CeilingFitConfig, SavedCeiling, is_ceiling, load_ceiling, save_ceiling
from ..ceilings.privileged_ceiling import PRIVILEGED, fit_privileged_ceiling
from ..ceilings.state_ceiling import CEILING, ceiling_predictor, fit_ceiling
from ..cli import command
from ..dataset_contract import read_navigation_metadata
from ..eval.baselines import BASELINES
from ..eval.configuration_eval import DatasetRef, EvalConfig, PolicyRef
from ..eval.evaluate import evaluate
from ..eval.plots import plot_cases, plot_l2_against_horizon, plot_learning_curves
from ..eval.predictors import PolicyPredictor, Predictor
from ..eval.report import write_tables
from ..utils.jsonl_log import write_atomic
from ..utils.setting_ranges import check_fields
from ..world.synthetic_data import planned_scene_seeds, prepare_synthetic_data, recorded_scene_seeds
from .claims import check_claim, check_claims, claims_table
from .closed_loop_suite import (
    check_closed_loop_spec,
    check_seeds_disjoint,
    closed_loop_learning_curve,
    run_closed_loop,
)
from .configuration_suite import METHOD_RANGES, SUITE_RANGES, BenchmarkConfig, DatasetSpec, MethodSpec
from .owned_paths import check_name, check_owned, check_unique_names, remove_owned
from .training_runs import resolve_checkpoint_refs, run_files, samples_seen, saved_checkpoints, train_method

logger = logging.getLogger(__name__)
# The fitted baselines: trained on the suite's train_dataset, kept at their best validation_dataset point.
CEILINGS = (CEILING, PRIVILEGED)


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


# What a suite writes directly under output_dir besides OUT/<test>/ (synthetic data: raw/, data/).
SUITE_ENTRIES = frozenset(
    {
        "runs",
        "eval",
        "ceilings",
        "learning_curves",
        "closed_loop",
        "raw",
        "data",
        "benchmark.json",
        "learning_curve.png",
    }
)


def _runs_root(cfg: BenchmarkConfig) -> Path:
    return Path(cfg.output_dir) / "runs"


def _eval_root(cfg: BenchmarkConfig) -> Path:
    return Path(cfg.output_dir) / "eval"


def _curves_root(cfg: BenchmarkConfig) -> Path:
    return Path(cfg.output_dir) / "learning_curves"


def _ceilings_root(cfg: BenchmarkConfig) -> Path:
    return Path(cfg.output_dir) / "ceilings"


def _closed_loop_root(cfg: BenchmarkConfig) -> Path:
    return Path(cfg.output_dir) / "closed_loop"


def _closed_loop_curve_root(cfg: BenchmarkConfig, method: str) -> Path:
    return _curves_root(cfg) / method / "closed_loop"


def _trained(method: MethodSpec) -> bool:
    return not (method.baseline or method.checkpoint)


def check_suite(cfg: BenchmarkConfig) -> None:
    """Refuse, before any data is built or training starts, what would make the suite write or remove
    outside its output_dir or fail after hours: names that are no names or given twice, claims naming a
    method it does not evaluate or an unknown metric, a closed-loop section naming what it does not train,
    and a folder it would remove that is a symbolic link or lies outside output_dir."""
    check_name("suite", cfg.name)
    if Path(cfg.output_dir).exists() and not Path(cfg.output_dir).is_dir():
        raise ValueError(f"output_dir {cfg.output_dir} is a file, not a folder")
    check_fields(cfg, SUITE_RANGES)
    check_unique_names("method", [m.name for m in cfg.methods])
    check_unique_names("test set", [t.name for t in cfg.test_datasets])
    for test in cfg.test_datasets:  # OUT/<test>/ holds its report, beside the suite's own folders
        if test.name.lower() in SUITE_ENTRIES:
            raise ValueError(
                f"test set name {test.name!r} is taken by the suite's own {test.name} under output_dir; "
                f"choose another (taken: {sorted(SUITE_ENTRIES)})"
            )
    for method in cfg.methods:
        check_fields(method, METHOD_RANGES, prefix=f"methods.{method.name}.")
        if method.baseline is not None and method.baseline not in (*BASELINES, *CEILINGS):
            raise ValueError(
                f"method {method.name}: unknown baseline {method.baseline!r}; choose one of "
                f"{sorted([*BASELINES, *CEILINGS])}"
            )
        missing = cfg.train_dataset is None or cfg.validation_dataset is None
        if method.baseline in CEILINGS and cfg.synthetic is None and missing:
            raise ValueError(
                f"method {method.name}: baseline {method.baseline} is fitted on train_dataset and "
                "validation_dataset; the suite names no such pair"
            )
    evaluated = [m.name for m in cfg.methods if m.evaluate]
    check_claims(cfg.claims, evaluated)
    if cfg.closed_loop is not None:
        _check_closed_loop(cfg)
    for method in cfg.methods:
        if _trained(method):
            for path in run_files(_runs_root(cfg) / method.name):
                check_owned(path, _runs_root(cfg))
        if method.learning_curve:
            check_owned(_curves_root(cfg) / method.name, _curves_root(cfg))
        if method.evaluate:
            for test in cfg.test_datasets:
                check_owned(_eval_root(cfg) / test.name / method.name, _eval_root(cfg))
    if cfg.closed_loop is not None:
        runs = evaluated if cfg.closed_loop.methods is None else cfg.closed_loop.methods
        for task in cfg.closed_loop_families().tasks:
            for name in [*runs, *cfg.closed_loop.references]:
                check_owned(_closed_loop_root(cfg) / task / name, _closed_loop_root(cfg))
        for name in cfg.closed_loop_curve_methods():
            check_owned(_closed_loop_curve_root(cfg, name), _curves_root(cfg))


def _check_closed_loop(cfg: BenchmarkConfig) -> None:
    """The closed-loop section's families, methods and references, its learning-curve methods, and its
    seeds against every recording of the suite's synthetic world (those it will generate and, once built,
    those its manifests list)."""
    spec = cfg.closed_loop
    families = cfg.closed_loop_families()
    drivers = [m.name for m in cfg.methods if m.evaluate and m.baseline in (None, *CEILINGS)]
    check_closed_loop_spec(spec, drivers, families)
    curves = {m.name for m in cfg.methods if m.learning_curve and _trained(m)}
    if spec.learning_curve_episodes:
        chosen = cfg.closed_loop_curve_methods()
        if not chosen:
            raise ValueError(
                f"closed_loop.learning_curve_episodes={spec.learning_curve_episodes} but no method has "
                "`learning_curve: true`: give one, or set learning_curve_episodes: 0."
            )
        if unknown := sorted(set(chosen) - curves):
            raise ValueError(
                f"closed_loop.learning_curve_methods {unknown} are not trained methods with "
                f"`learning_curve: true` (those: {sorted(curves)})."
            )
    if cfg.synthetic is not None:
        recordings = {**planned_scene_seeds(cfg.synthetic), **recorded_scene_seeds(Path(cfg.output_dir))}
        check_seeds_disjoint(spec, families, recordings)


# Beside an evaluation's metrics.json: everything that decided its numbers, so a rerun reuses it only then.
EVALUATION_KEY = "evaluation_key.json"


def _file_fingerprint(path: Path) -> list:
    stat = path.stat()
    return [path.name, stat.st_size, stat.st_mtime_ns]


def _dataset_fingerprint(root: Path) -> str:
    """A digest of the dataset's metadata and of every data file's size and time: a rewrite changes it."""
    digest = hashlib.sha256()
    for file in sorted(p for p in root.rglob("*") if p.is_file()):
        digest.update(json.dumps([str(file.relative_to(root)), *_file_fingerprint(file)[1:]]).encode())
    return digest.hexdigest()


def _evaluation_key(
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
        "checkpoint_files": [_file_fingerprint(p) for p in weights],
        "baseline": baseline,
        "dataset_root": str(Path(dataset.root).resolve()),
        "dataset_fingerprint": _dataset_fingerprint(Path(dataset.root)),
        "max_samples": max_samples,
        "horizons": sorted(int(h) for h in horizons),
        "policy_overrides": dict(overrides or {}),
        "sensitivity_samples": sensitivity_samples,
        "fitted_on": fitted_on,
    }


def _finished_evaluation(out: Path, key: dict, name: str) -> dict | None:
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


def _evaluate_once(
    name: str,
    predictor: Predictor | None,
    key: dict,
    dataset: DatasetSpec,
    out: Path,
    cfg: BenchmarkConfig,
    root: Path | None = None,
) -> dict:
    """The metrics of the evaluation `key` (`_evaluation_key`) describes: reused when complete, else
    (re)computed (an incomplete evaluation is removed first, only if it lies inside `root`, default the
    suite's eval/)."""
    root = _eval_root(cfg) if root is None else root
    check_owned(out, root)
    finished = _finished_evaluation(out, key, name)
    if finished is not None:
        return finished
    if out.exists():
        logger.info("%s: re-running the evaluation in %s", name, out)
        remove_owned(out, root)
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
    fitted_on = _ceiling_data(cfg) if method.baseline in CEILINGS else None
    ceiling: SavedCeiling | None = None
    results = []
    for test in tests:
        out = _eval_root(cfg) / test.name / method.name
        key = _evaluation_key(
            checkpoint, method.baseline, test, horizons, cfg.max_samples, overrides, sensitivity, fitted_on
        )
        unfinished = _finished_evaluation(out, key, method.name) is None
        if predictor is None and checkpoint is not None and unfinished:
            predictor = PolicyPredictor(checkpoint, cfg.device, cfg.trust_remote_code, overrides=overrides)
        if method.baseline in CEILINGS and unfinished:  # the privileged one looks up each test set's frames
            ceiling = ceiling or load_ceiling(fitted_ceiling(method, cfg))
            predictor = ceiling_predictor(ceiling, DatasetRef(root=test.root, repo_id=test.repo_id))
        results.append(_evaluate_once(method.name, predictor, key, test, out, cfg))
    return results


def fitted_ceiling(method: MethodSpec, cfg: BenchmarkConfig) -> Path:
    """OUT/ceilings/<method>/: its ceiling fitted on the suite's train split at the best validation point,
    which evaluation and closed loop both use; fitted again only when those datasets or the horizon
    changed."""
    folder = _ceilings_root(cfg) / method.name
    fitted_on = {**_ceiling_data(cfg), "horizon": max(method.horizons or cfg.horizons)}
    if is_ceiling(folder) and load_ceiling(folder).fit.get("fitted_on") == fitted_on:
        return folder
    train, val = (
        DatasetRef(root=d.root, repo_id=d.repo_id) for d in (cfg.train_dataset, cfg.validation_dataset)
    )
    fit = fit_privileged_ceiling if method.baseline == PRIVILEGED else fit_ceiling
    ceiling = fit(train, val, fitted_on["horizon"], CeilingFitConfig(), method.name)
    ceiling.fit["fitted_on"] = fitted_on
    save_ceiling(folder, ceiling)
    logger.info("%s: fitted on %d train samples", method.name, ceiling.fit["train_samples"])
    return folder


def _ceiling_data(cfg: BenchmarkConfig) -> dict:
    """The datasets a ceiling is fitted on, as its evaluation key records them."""
    return {
        role: {"root": str(Path(d.root).resolve()), "fingerprint": _dataset_fingerprint(Path(d.root))}
        for role, d in (("train", cfg.train_dataset), ("validation", cfg.validation_dataset))
    }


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
        out = _curves_root(cfg) / method.name / f"{step:06d}"
        key = _evaluation_key(
            checkpoint,
            None,
            cfg.validation_dataset,
            [cfg.learning_curve_horizon],
            cfg.learning_curve_samples,
            method.eval_policy_overrides,
            sensitivity_samples=0,  # a learning curve's points need L2 only
        )
        metrics = _evaluate_once(
            f"{method.name}@{step}", None, key, cfg.validation_dataset, out, cfg, root=_curves_root(cfg)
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
        _closed_loop_curve_root(cfg, method.name),
        cfg,
        method.eval_policy_overrides,
    )


def _train_all(cfg: BenchmarkConfig) -> dict[str, Path | None]:
    checkpoints: dict[str, Path | None] = {}
    for method in cfg.methods:
        if not _trained(method):
            checkpoints[method.name] = Path(method.checkpoint) if method.checkpoint else None
            continue
        if cfg.train_dataset is None:
            raise ValueError(f"Method {method.name} needs training but the suite names no train_dataset.")
        checkpoints[method.name] = train_method(
            method.name,
            resolve_checkpoint_refs(method.train_args, checkpoints),
            cfg.train_dataset.repo_id,
            cfg.train_dataset.root,
            _runs_root(cfg) / method.name,
            runs_root=_runs_root(cfg),
        )
    return checkpoints


def _write_test_report(test: DatasetSpec, rows: list[dict], methods: list[MethodSpec], cfg: BenchmarkConfig):
    """OUT/<test>/: metrics tables, claims, L2-against-horizon and the cases figure."""
    out = Path(cfg.output_dir) / test.name
    out.mkdir(parents=True, exist_ok=True)
    write_tables(rows, out)
    eval_dir = _eval_root(cfg) / test.name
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

    Returns the metrics of every evaluated method per test set.
    """
    check_suite(cfg)
    if cfg.synthetic is not None:
        use_synthetic_data(cfg)
        check_suite(cfg)  # again with the test sets it added
    evaluated = [m for m in cfg.methods if m.evaluate]
    if not evaluated or not cfg.test_datasets:
        raise ValueError("A benchmark needs at least one evaluated method and one test dataset.")
    checkpoints = _train_all(cfg)
    curves = {
        m.name: learning_curve(m, _runs_root(cfg) / m.name, cfg) for m in cfg.methods if m.learning_curve
    }
    closed_curves = {
        m.name: closed_loop_curve(m, _runs_root(cfg) / m.name, cfg)
        for m in cfg.methods
        if m.name in cfg.closed_loop_curve_methods()
    }
    if curves or closed_curves:
        plot_learning_curves(
            curves,
            cfg.learning_curve_horizon,
            Path(cfg.output_dir) / "learning_curve.png",
            closed_loop=closed_curves,
            closed_loop_tasks=cfg.closed_loop_families().curve_tasks if closed_curves else None,
        )
    per_method = [evaluate_method(m, checkpoints[m.name], cfg.test_datasets, cfg) for m in evaluated]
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
        closed = run_closed_loop(cfg.closed_loop, trained, _closed_loop_root(cfg), cfg, families)
        summary["closed_loop"] = closed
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
