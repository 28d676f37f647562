"""A suite checked before any data is built or any training starts: what would write or remove outside its
output_dir, or fail after hours, is refused up front."""

from pathlib import Path

from ..eval.baselines import BASELINES
from ..utils.setting_ranges import check_fields
from ..world.synthetic_data import planned_scene_seeds, recorded_scene_seeds
from .claims import check_claims
from .closed_loop_suite import check_closed_loop_spec, check_seeds_disjoint
from .configuration_suite import METHOD_RANGES, SUITE_RANGES, BenchmarkConfig
from .fitted_ceilings import CEILINGS
from .owned_paths import check_name, check_owned, check_unique_names
from .suite_layout import (
    SUITE_ENTRIES,
    closed_loop_curve_root,
    closed_loop_root,
    curves_root,
    eval_root,
    is_trained,
    runs_root,
)
from .training_runs import run_files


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
        if method.world_pretrained_backbone and not (
            is_trained(method) and {"--policy.type=act", "--policy.type=diffusion"} & set(method.train_args)
        ):
            raise ValueError(
                f"method {method.name}: world_pretrained_backbone starts a ResNet-18 camera encoder, so the "
                "method must be trained here with --policy.type=act or --policy.type=diffusion"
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
        if is_trained(method):
            for path in run_files(runs_root(cfg) / method.name):
                check_owned(path, runs_root(cfg))
        if method.learning_curve:
            check_owned(curves_root(cfg) / method.name, curves_root(cfg))
        if method.evaluate:
            for test in cfg.test_datasets:
                check_owned(eval_root(cfg) / test.name / method.name, eval_root(cfg))
    if cfg.closed_loop is not None:
        runs = evaluated if cfg.closed_loop.methods is None else cfg.closed_loop.methods
        for task in cfg.closed_loop_families().tasks:
            for name in [*runs, *cfg.closed_loop.references]:
                check_owned(closed_loop_root(cfg) / task / name, closed_loop_root(cfg))
        for name in cfg.closed_loop_curve_methods():
            check_owned(closed_loop_curve_root(cfg, name), curves_root(cfg))


def _check_closed_loop(cfg: BenchmarkConfig) -> None:
    """The closed-loop section's families, methods and references, its learning-curve methods, and its
    seeds against every recording of the suite's synthetic world (those it will generate and, once built,
    those its manifests list)."""
    spec = cfg.closed_loop
    families = cfg.closed_loop_families()
    drivers = [m.name for m in cfg.methods if m.evaluate and m.baseline in (None, *CEILINGS)]
    check_closed_loop_spec(spec, drivers, families)
    curves = {m.name for m in cfg.methods if m.learning_curve and is_trained(m)}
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
