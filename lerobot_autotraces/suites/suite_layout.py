"""Where a suite writes under its output_dir: one folder per kind of output, each the root that
`owned_paths.remove_owned` removes inside."""

from pathlib import Path

from .configuration_suite import BenchmarkConfig, MethodSpec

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
        "wall_clock.jsonl",
        "wall_clock.md",
    }
)


def runs_root(cfg: BenchmarkConfig) -> Path:
    return Path(cfg.output_dir) / "runs"


def eval_root(cfg: BenchmarkConfig) -> Path:
    return Path(cfg.output_dir) / "eval"


def curves_root(cfg: BenchmarkConfig) -> Path:
    return Path(cfg.output_dir) / "learning_curves"


def ceilings_root(cfg: BenchmarkConfig) -> Path:
    return Path(cfg.output_dir) / "ceilings"


def closed_loop_root(cfg: BenchmarkConfig) -> Path:
    return Path(cfg.output_dir) / "closed_loop"


def closed_loop_curve_root(cfg: BenchmarkConfig, method: str) -> Path:
    return curves_root(cfg) / method / "closed_loop"


def is_trained(method: MethodSpec) -> bool:
    """A method the suite trains itself (neither a baseline nor a given checkpoint): it owns runs/<name>."""
    return not (method.baseline or method.checkpoint)
