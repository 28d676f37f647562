"""The closed-loop section of a benchmark suite: every method and reference drives the same seeded episodes
of each scene family (those the suite trained on and the held-out one), each method is paired with the
references (and the suite's `compare_to`) episode by episode within a family, and the methods that draw
learning curves also drive a few validation episodes at every saved checkpoint."""

from contextlib import nullcontext
from dataclasses import dataclass, field, fields
from pathlib import Path

from ..envs.social_nav_env import check_env_settings
from ..eval.closed_loop import (
    DEFAULT_TASK,
    TABLE_METRICS,
    cell,
    check_counts,
    evaluate_closed_loop,
    pair,
    read_runs,
    summarize,
    task_list,
)
from ..eval.closed_loop_drivers import REFERENCES
from ..eval.configuration_eval import SEED_LIMIT, ClosedLoopConfig, EvalConfig, PolicyRef
from ..utils.setting_ranges import Range, check_fields
from .wall_clock import WallClock

# Paired differences reported against the compared method and the references.
COMPARED_METRICS = ("success", "collision", "spl")
REPORT_FILE = "closed_loop.md"
# The range of each closed-loop suite setting beside those `autotraces-eval` checks (episodes, batch).
SUITE_CLOSED_LOOP_RANGES: dict[str, Range] = {
    "seed": Range(0, SEED_LIMIT - 1, whole=True),
    "learning_curve_seed": Range(0, SEED_LIMIT - 1, whole=True),
    "trained_episodes": Range(1, 100_000, whole=True, optional=True),
    "learning_curve_episodes": Range(0, 100_000, whole=True),
}


@dataclass
class ClosedLoopSpec(ClosedLoopConfig):
    """`autotraces-eval`'s closed-loop settings (the families, episodes, seed, time limit, batch, re-planning,
    plots) and what only a suite has: the references, the methods, the pairing and the learning curve.

    `tasks` None: every family the suite's synthetic world trains on plus its held-out one (`office`
    without a `synthetic:` section); `task: office` is the older single-family form of `tasks: [office]`.
    """

    # Episodes of each family the suite trained on, if not `episodes` (held-out families run `episodes`).
    trained_episodes: int | None = None
    # References that need no training, run beside the suite's methods.
    references: list[str] = field(default_factory=lambda: ["expert", "straight_to_goal", "constant_velocity"])
    # The suite's methods to run (None = every evaluated method with a checkpoint, and the fitted ceilings;
    # [] = references only).
    methods: list[str] | None = None
    # Method every other is compared with (paired over episodes); None = the first run. Every method is
    # also paired with each reference.
    compare_to: str | None = None
    # Closed-loop learning curve: episodes per family at every checkpoint a `learning_curve: true` method
    # saved (0 = none), on validation seeds learning_curve_seed, + 1, ... (never the reported ones).
    learning_curve_episodes: int = 0
    # Seed of the first learning-curve episode.
    learning_curve_seed: int = 5000
    # Families of the learning curve (None: those the suite's synthetic world trains on, else `tasks`).
    learning_curve_tasks: list[str] | str | None = None
    # Methods with a closed-loop learning curve (None: every method with `learning_curve: true`).
    learning_curve_methods: list[str] | None = None


@dataclass(frozen=True)
class Families:
    """The families a closed-loop section runs, and what the suite's training data says about them."""

    # Families of the reported episodes, in order.
    tasks: list[str]
    # Families the suite's synthetic world trains on ([] without one: not known).
    trained: list[str]
    # The synthetic world's held-out family ([] without one).
    held_out: list[str]
    # Families of the closed-loop learning curve.
    curve_tasks: list[str]

    def kind(self, task: str) -> str:
        if task in self.trained:
            return "trained on"
        if self.trained or self.held_out:
            return "held out, never trained on"
        return "training families not known"


def closed_loop_families(spec: ClosedLoopSpec, synthetic=None) -> Families:
    """The families `spec` runs, given the suite's `synthetic:` section (None when it has none)."""
    if spec.task is not None and spec.tasks is not None:
        raise ValueError(
            f"closed_loop.task={spec.task!r} and closed_loop.tasks={spec.tasks!r}: give one (tasks: a list)."
        )
    named = task_list(spec.tasks if spec.task is None else [spec.task], "closed_loop.tasks")
    trained = task_list(synthetic.families, "synthetic.families") if synthetic else []
    held_out = [synthetic.held_out_family] if synthetic and synthetic.held_out_family not in trained else []
    tasks = named or [*trained, *held_out] or [DEFAULT_TASK]
    curve = task_list(spec.learning_curve_tasks, "closed_loop.learning_curve_tasks") or trained or tasks
    return Families(tasks=tasks, trained=trained, held_out=held_out, curve_tasks=curve)


def episodes_of(spec: ClosedLoopSpec, families: Families, task: str) -> int:
    """Episodes of `task`: `trained_episodes` for a trained family when given, else `episodes`."""
    if task in families.trained and spec.trained_episodes is not None:
        return spec.trained_episodes
    return spec.episodes


def seed_ranges(spec: ClosedLoopSpec, families: Families) -> list[tuple[str, int, int]]:
    """(what, first seed, count) of every block of seeds the section runs."""
    ranges = [
        (f"closed_loop on {task}", spec.seed, episodes_of(spec, families, task)) for task in families.tasks
    ]
    if spec.learning_curve_episodes:
        ranges.append(("closed_loop learning curve", spec.learning_curve_seed, spec.learning_curve_episodes))
    return ranges


def check_seeds_disjoint(spec: ClosedLoopSpec, families: Families, recordings: dict[int, str]) -> None:
    """Refuse a closed-loop seed that is the scene seed of one of the suite's recordings (a closed-loop
    episode's scene is seeded by its seed directly, so it would replay a scene the policies learned from or
    were validated on)."""
    for what, start, count in seed_ranges(spec, families):
        for seed in sorted(s for s in recordings if start <= s < start + count):
            raise ValueError(
                f"{what}: seed {seed} (of seeds {start}-{start + count - 1}) is the scene seed of the "
                f"recording {recordings[seed]}: closed-loop episodes must be scenes no recording was made "
                "in; move closed_loop.seed (or learning_curve_seed) past it."
            )


def check_closed_loop_spec(
    spec: ClosedLoopSpec, trained: list[str], families: Families | None = None
) -> None:
    """Refuse, before any training, a closed-loop section that names what the suite does not train, an
    unknown family, or runs no episode, or whose learning-curve seeds are reported ones too."""
    families = families or closed_loop_families(spec)
    check_counts(spec.episodes, spec.batch_size, where="closed_loop.")
    check_env_settings({"episode_time_s": spec.episode_time_s}, where="closed_loop.")
    check_fields(spec, SUITE_CLOSED_LOOP_RANGES, prefix="closed_loop.")
    episodes = spec.learning_curve_episodes
    if episodes:
        reported = max(episodes_of(spec, families, task) for task in families.tasks)
        start, end = spec.learning_curve_seed, spec.learning_curve_seed + episodes
        if start < spec.seed + reported and spec.seed < end:
            raise ValueError(
                f"closed_loop.learning_curve_seed={start} ({episodes} episodes) overlaps the reported "
                f"seeds {spec.seed}-{spec.seed + reported - 1}: the learning curve runs validation seeds of "
                "its own."
            )
    unknown = sorted(set(spec.methods or []) - set(trained))
    if unknown:
        raise ValueError(
            f"closed_loop.methods {unknown} are not among the suite's trained or fitted methods {trained}."
        )
    bad = sorted(set(spec.references) - set(REFERENCES))
    if bad:
        raise ValueError(f"closed_loop.references {bad} are unknown; choose from {REFERENCES}.")
    runs = [*(trained if spec.methods is None else spec.methods), *spec.references]
    if not runs:
        raise ValueError("closed_loop runs nothing: name methods or references.")
    if spec.compare_to is not None and spec.compare_to not in runs:
        raise ValueError(f"closed_loop.compare_to={spec.compare_to!r} is not one of the runs {runs}.")


def _eval_config(spec: ClosedLoopSpec, cfg, episodes: dict, **settings) -> EvalConfig:
    """One method's `autotraces-eval` run: the spec's closed-loop settings, with `episodes` (one family's
    task, episodes, seed, ...) in place of the section's own."""
    shared = {f.name: getattr(spec, f.name) for f in fields(ClosedLoopConfig)}
    closed_loop = ClosedLoopConfig(**{**shared, "tasks": None, **episodes})
    return EvalConfig(
        closed_loop=closed_loop, device=cfg.device, trust_remote_code=cfg.trust_remote_code, **settings
    )


def run_closed_loop(
    spec: ClosedLoopSpec,
    checkpoints: dict[str, Path | None],
    out: Path,
    cfg,
    families: Families | None = None,
    wall_clock: WallClock | None = None,
) -> dict:
    """Run each family's episodes with every method and reference (resumable) into OUT/<family>/<method>,
    pair each method with `compare_to` and each reference, and write OUT/closed_loop.md. `wall_clock`
    times each family's run of each driver."""
    families = families or closed_loop_families(spec)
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
    bootstrap = EvalConfig().bootstrap
    by_task = {}
    for task in families.tasks:
        results = {}
        for name in [reference, *[n for n in drivers if n != reference]]:
            path, baseline = drivers[name]
            eval_cfg = _eval_config(
                spec,
                cfg,
                {
                    "task": task,
                    "episodes": episodes_of(spec, families, task),
                    "n_action_steps": spec.n_action_steps if path else None,
                    "steer_waypoint": spec.steer_waypoint if path else 1,
                },
                policy=PolicyRef(path=path),
                baseline=baseline,
                policy_overrides=dict(overrides.get(name, {})) if path else {},
                output_dir=str(out / task / name),
                name=name,
                compare_to=None if name == reference else str(out / task / reference),
            )
            with wall_clock.phase(f"closed loop {task} {name}") if wall_clock else nullcontext():
                results[name] = evaluate_closed_loop(eval_cfg)
        for name in names:  # each method against every reference, over the same episodes
            results[name]["paired"] = {
                other: pair(out / task / name, out / task / other, bootstrap) for other in spec.references
            }
        by_task[task] = results
    summary = {"trained_families": families.trained, "held_out_families": families.held_out, "tasks": by_task}
    (out / REPORT_FILE).write_text(closed_loop_report(by_task, reference, spec, families, names))
    return summary


def _paired_cells(paired: dict) -> list[str]:
    cells = []
    for metric in COMPARED_METRICS:
        d = paired[metric]
        ci = d["difference_ci"]
        interval = "" if ci is None else f" [{ci[0]:+.2f}, {ci[1]:+.2f}]"
        cells.append(f"{d['difference']:+.2f}{interval}: {d['verdict']}")
    return cells


def _seeds(start: int, count: int) -> str:
    if count == 1:
        return f"1 episode, seed {start}"
    return f"{count} episodes, seeds {start}-{start + count - 1}"


def closed_loop_report(
    by_task: dict[str, dict[str, dict]],
    reference: str,
    spec: ClosedLoopSpec,
    families: Families,
    methods: list[str] | None = None,
) -> str:
    """Markdown: which families were trained on and which are held out, then per family each run's metrics
    with 95 % intervals, its paired differences to `reference` and each method's to the references."""
    methods = [] if methods is None else methods
    named = lambda tasks: ", ".join(f"`{t}`" for t in tasks) or "none"  # noqa: E731
    if families.trained or families.held_out:
        origin = (
            f"Trained on (the suite's synthetic world): {named(families.trained)}; held out, never trained "
            f"on: {named([t for t in families.tasks if t not in families.trained])}."
        )
    else:
        origin = (
            "The suite's training data is not its own synthetic world: which families it covers is not known."
        )
    lines = [
        f"# Closed loop on {named(families.tasks)} ({spec.episode_time_s:g} s limit)\n",
        origin + "\n",
        "Each family runs its own block of seeded episodes; within a family every method drives the same "
        "episodes. Means with 95 % bootstrap intervals over episodes. `s / step` is the policy's own time "
        "per step (re-plans included).\n",
    ]
    header = "| method | s / step | " + " | ".join(label for _, label in TABLE_METRICS) + " |"
    for task, results in by_task.items():
        count = episodes_of(spec, families, task)
        lines += [
            f"## `{task}` ({families.kind(task)}): {_seeds(spec.seed, count)}\n",
            header,
            "|" + "---|" * (len(TABLE_METRICS) + 2),
        ]
        for name, result in results.items():
            cells = [cell(result["metrics"][metric]) for metric, _ in TABLE_METRICS]
            lines.append(f"| {name} | {result['policy_s_per_step']:.3f} | " + " | ".join(cells) + " |")
        lines += [
            "",
            f"Paired differences to `{reference}` over the same episodes (method minus {reference}):\n",
            "| method | " + " | ".join(COMPARED_METRICS) + " |",
            "|" + "---|" * (len(COMPARED_METRICS) + 1),
        ]
        for name, result in results.items():
            if name != reference:
                lines.append(
                    f"| {name} | " + " | ".join(_paired_cells(result["comparison"]["metrics"])) + " |"
                )
        paired = [(name, other) for name in methods for other in results[name].get("paired", {})]
        if paired:
            lines += [
                "",
                "Each method against each reference over the same episodes (method minus reference):\n",
                "| method | reference | " + " | ".join(COMPARED_METRICS) + " |",
                "|" + "---|" * (len(COMPARED_METRICS) + 2),
            ]
            for name, other in paired:
                cells = _paired_cells(results[name]["paired"][other])
                lines.append(f"| {name} | {other} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def closed_loop_learning_curve(
    spec: ClosedLoopSpec,
    name: str,
    checkpoints: list[tuple[int, Path, int | None]],
    families: Families,
    out: Path,
    cfg,
    overrides: dict | None = None,
) -> list[dict]:
    """Success over `learning_curve_episodes` validation episodes of each learning-curve family at every
    saved checkpoint ((step, checkpoint, samples seen)), into OUT/<family>/<step>/ (resumable): one point
    per checkpoint, pooled over the families with a 95 % interval, and each family's own rate."""
    bootstrap = EvalConfig().bootstrap
    points = []
    for step, checkpoint, samples in checkpoints:
        rows, per_task = [], {}
        for task in families.curve_tasks:
            folder = out / task / f"{step:06d}"
            eval_cfg = _eval_config(
                spec,
                cfg,
                {
                    "task": task,
                    "episodes": spec.learning_curve_episodes,
                    "seed": spec.learning_curve_seed,
                    "max_plots": 2,
                },
                policy=PolicyRef(path=str(checkpoint)),
                policy_overrides=dict(overrides or {}),
                output_dir=str(folder),
                name=f"{name}@{step}",
            )
            result = evaluate_closed_loop(eval_cfg)
            per_task[task] = result["metrics"]["success"]["mean"]
            ran = read_runs(folder)
            rows += [ran[seed] for seed in result["seeds"]]
        pooled = summarize(rows, bootstrap)
        points.append(
            {
                "step": step,
                "samples": samples,
                "episodes": len(rows),
                "success": pooled["success"]["mean"],
                "success_ci": pooled["success"]["ci"],
                "collision": pooled["collision"]["mean"],
                "tasks": per_task,
            }
        )
    return points
