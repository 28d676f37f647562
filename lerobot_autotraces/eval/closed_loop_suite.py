"""The closed-loop section of a benchmark suite: every method and reference drives the same seeded episodes
of one scene family, and each is compared with the suite's reference method episode by episode."""

from dataclasses import dataclass, field
from pathlib import Path

from .closed_loop import check_counts, evaluate_closed_loop
from .closed_loop_drivers import REFERENCES
from .evaluate import EvalConfig, PolicyRef

# Columns of the closed-loop table: metric, and how it reads.
TABLE_METRICS = (
    ("success", "success"),
    ("collision_person", "hit person"),
    ("collision_obstacle", "hit obstacle"),
    ("timeout", "timeout"),
    ("spl", "SPL"),
    ("min_person_distance_m", "min gap (m)"),
    ("personal_space_share", "< 1.2 m"),
    ("path_irregularity_rad_per_m", "irregularity (rad/m)"),
)
# Paired differences reported against the reference method.
COMPARED_METRICS = ("success", "collision", "spl")


@dataclass
class ClosedLoopSpec:
    # Scene family of the episodes (a held-out family tests generalisation).
    task: str = "office"
    # Episodes per method, seeds seed, seed + 1, ... (the same for every method).
    episodes: int = 16
    # Seed of the first episode.
    seed: int = 1000
    # An episode is truncated after this long (s).
    episode_time_s: float = 120.0
    # Environments stepped together (one batched policy call per step).
    batch_size: int = 8
    # Motions every policy executes before it re-plans (None = each checkpoint's own).
    n_action_steps: int | None = None
    # References that need no training, run beside the suite's methods.
    references: list[str] = field(default_factory=lambda: ["expert", "straight_to_goal", "constant_velocity"])
    # The suite's methods to run (None = every evaluated method with a checkpoint; [] = references only).
    methods: list[str] | None = None
    # Method every other is compared with (paired over episodes); None = the first run.
    compare_to: str | None = None


def check_closed_loop_spec(spec: ClosedLoopSpec, trained: list[str]) -> None:
    """Refuse, before any training, a closed-loop section that names what the suite does not train, or
    runs no episode."""
    check_counts(spec.episodes, spec.batch_size, where="closed_loop.")
    unknown = sorted(set(spec.methods or []) - set(trained))
    if unknown:
        raise ValueError(
            f"closed_loop.methods {unknown} are not among the suite's trained methods {trained}."
        )
    bad = sorted(set(spec.references) - set(REFERENCES))
    if bad:
        raise ValueError(f"closed_loop.references {bad} are unknown; choose from {REFERENCES}.")
    runs = [*(trained if spec.methods is None else spec.methods), *spec.references]
    if not runs:
        raise ValueError("closed_loop runs nothing: name methods or references.")
    if spec.compare_to is not None and spec.compare_to not in runs:
        raise ValueError(f"closed_loop.compare_to={spec.compare_to!r} is not one of the runs {runs}.")


def run_closed_loop(spec: ClosedLoopSpec, checkpoints: dict[str, Path | None], out: Path, cfg) -> dict:
    """Run each method's episodes (resumable), then the paired comparisons; write OUT/closed_loop.md."""
    if spec.methods is None:
        names = [name for name, path in checkpoints.items() if path is not None]
    else:
        names = spec.methods
    drivers = {name: (str(checkpoints[name]), None) for name in names}
    drivers.update({name: (None, name) for name in spec.references})
    if not drivers:
        raise ValueError("closed_loop runs nothing: name methods or references.")
    reference = spec.compare_to or next(iter(drivers))
    overrides = {m.name: m.eval_policy_overrides for m in cfg.methods}
    results = {}
    for name in [reference, *[n for n in drivers if n != reference]]:
        path, baseline = drivers[name]
        eval_cfg = EvalConfig(
            policy=PolicyRef(path=path),
            baseline=baseline,
            closed_loop=True,
            task=spec.task,
            episodes=spec.episodes,
            seed=spec.seed,
            episode_time_s=spec.episode_time_s,
            batch_size=spec.batch_size,
            n_action_steps=spec.n_action_steps if path else None,
            policy_overrides=dict(overrides.get(name, {})) if path else {},
            output_dir=str(out / name),
            name=name,
            device=cfg.device,
            trust_remote_code=cfg.trust_remote_code,
            compare_to=None if name == reference else str(out / reference),
        )
        results[name] = evaluate_closed_loop(eval_cfg)
    (out / "closed_loop.md").write_text(closed_loop_report(results, reference, spec))
    return results


def _cell(row: dict) -> str:
    if row["mean"] is None:
        return "—"
    ci = "" if row["ci"] is None else f" [{row['ci'][0]:.2f}, {row['ci'][1]:.2f}]"
    return f"{row['mean']:.2f}{ci}"


def closed_loop_report(results: dict[str, dict], reference: str, spec: ClosedLoopSpec) -> str:
    """Markdown: each method's metrics with 95 % intervals, then its paired differences to `reference`."""
    header = "| method | s / step | " + " | ".join(label for _, label in TABLE_METRICS) + " |"
    lines = [
        f"# Closed loop on `{spec.task}` ({spec.episodes} seeded episodes from seed {spec.seed}, "
        f"{spec.episode_time_s:g} s limit)\n",
        "Means with 95 % bootstrap intervals over episodes; every method drives the same episodes. "
        "`s / step` is the policy's own time per step (re-plans included).\n",
        header,
        "|" + "---|" * (len(TABLE_METRICS) + 2),
    ]
    for name, result in results.items():
        cells = [_cell(result["metrics"][metric]) for metric, _ in TABLE_METRICS]
        lines.append(f"| {name} | {result['policy_s_per_step']:.3f} | " + " | ".join(cells) + " |")
    lines += [
        "",
        f"Paired differences to `{reference}` over the same episodes (method minus {reference}):\n",
        "| method | " + " | ".join(COMPARED_METRICS) + " |",
        "|" + "---|" * (len(COMPARED_METRICS) + 1),
    ]
    for name, result in results.items():
        if name == reference:
            continue
        paired = result["comparison"]["metrics"]
        cells = []
        for metric in COMPARED_METRICS:
            d = paired[metric]
            ci = d["difference_ci"]
            interval = "" if ci is None else f" [{ci[0]:+.2f}, {ci[1]:+.2f}]"
            cells.append(f"{d['difference']:+.2f}{interval}: {d['verdict']}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
