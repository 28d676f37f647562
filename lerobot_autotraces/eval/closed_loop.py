"""`autotraces-eval --closed_loop.*`: one method driving seeded social-navigation episodes.

    autotraces-eval --policy.path=CKPT --closed_loop.task=office --closed_loop.episodes=20 --output_dir=OUT
    autotraces-eval --baseline=expert --closed_loop.task=office --closed_loop.episodes=20 --output_dir=OUT
    autotraces-eval --policy.path=CKPT --closed_loop.tasks=corridor,plaza,office --output_dir=OUT

Episode k runs the scene of seed `seed + k` (the same seeds for every method, so methods are compared
episode by episode). Each finished episode is appended to OUT/episodes.jsonl as it ends (a rerun with the
same settings runs only the missing seeds; every row is checked, see `jsonl_log`); OUT/metrics.json,
written last and atomically, holds every social-navigation metric's mean with a 95 % bootstrap interval
over episodes. With `--tasks`, each family runs its own block of those seeds into OUT/<task>/ (as one
`--task` run writes OUT; `--compare_to=OTHER` pairs with OTHER/<task>), then OUT/summary.json and
OUT/summary.md hold every family's metrics side by side.
"""

import json
import logging
import time
from dataclasses import replace
from pathlib import Path
from typing import TextIO

import numpy as np
from tqdm import tqdm

from ..envs import AutoTracesSocialNavEnv, SocialNavEnv
from ..suites.owned_paths import remove_owned
from ..utils.jsonl_log import JsonlLogError, missing_fields, open_for_append, read_log, write_atomic
from ..utils.setting_ranges import check_ranges
from ..world.scenes import FAMILIES
from .closed_loop_drivers import REFERENCES, Driver, ReferenceDriver, make_driver, stack_observations
from .configuration_eval import CLOSED_LOOP_RANGES, EvalConfig
from .metrics import Bootstrap, EvalError, cluster_bootstrap_ci, paired_difference
from .rollout_plots import RolloutPicture, outcome, plot_rollouts

logger = logging.getLogger(__name__)
EPISODES_FILE = "episodes.jsonl"
# Top-down picture of each episode run (seed_<seed>.npz), from which rollouts.png is drawn.
ROLLOUTS_DIR = "rollouts"
METRICS_FILE = "metrics.json"
# What `--tasks` writes beside OUT/<task>/: every family's metrics side by side.
SUMMARY_FILE = "summary.json"
# The scene family of a run that names none.
DEFAULT_TASK = "office"
# Reported metrics, each with whether higher is better (for paired comparisons).
HIGHER_IS_BETTER = {
    "success": True,
    "collision": False,
    "collision_obstacle": False,
    "collision_person": False,
    "timeout": False,
    "time_to_goal_s": False,
    "path_length_ratio": False,
    "spl": True,
    "min_person_distance_m": True,
    "intimate_space_share": False,
    "personal_space_share": False,
    "path_irregularity_rad_per_m": False,
    "mean_jerk_mps3": False,
}


# Columns of the closed-loop tables: metric, and how it reads.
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


def task_list(value: str | list[str] | None, where: str = "--closed_loop.tasks") -> list[str]:
    """Scene families from a list or a comma-separated string, each known and named once."""
    if value is None:
        return []
    names = (
        [t.strip() for t in value.split(",")] if isinstance(value, str) else [str(t).strip() for t in value]
    )
    if not names or any(not name for name in names):
        raise EvalError(f"{where}={value!r}: name scene families, e.g. corridor,plaza,street,office.")
    unknown = [name for name in names if name not in FAMILIES]
    if unknown:
        raise EvalError(f"{where}: unknown scene families {unknown}; choose from {list(FAMILIES)}.")
    twice = sorted({name for name in names if names.count(name) > 1})
    if twice:
        raise EvalError(f"{where}: {twice} named more than once.")
    return names


def _settings(cfg: EvalConfig) -> dict:
    """What makes two runs' episodes the same: a resumed run must match them."""
    loop = cfg.closed_loop
    settings = {
        "method": cfg.policy.path or cfg.baseline,
        "task": loop.task,
        "seed": loop.seed,
        "episode_time_s": loop.episode_time_s,
        "batch_size": loop.batch_size,
        "n_action_steps": loop.n_action_steps,
    }
    if cfg.policy_overrides:  # only when given: episodes run before the option existed still resume
        settings["policy_overrides"] = cfg.policy_overrides
    if loop.steer_waypoint != 1:
        settings["steer_waypoint"] = loop.steer_waypoint
    return settings


def _make_driver(cfg: EvalConfig, env_cfg: AutoTracesSocialNavEnv) -> Driver:
    if (cfg.policy.path is None) == (cfg.baseline is None):
        raise EvalError("give exactly one of --policy.path=CHECKPOINT or --baseline=NAME.")
    if cfg.baseline is not None:
        if cfg.baseline not in REFERENCES:
            raise EvalError(f"--baseline={cfg.baseline} has no closed-loop form; choose one of {REFERENCES}.")
        if cfg.closed_loop.steer_waypoint != 1:
            raise EvalError(
                f"--closed_loop.steer_waypoint={cfg.closed_loop.steer_waypoint}: --baseline={cfg.baseline} "
                "predicts no waypoints."
            )
        return ReferenceDriver(cfg.baseline, env_cfg.history_length)
    loop, overrides = cfg.closed_loop, cfg.policy_overrides
    return make_driver(
        cfg.policy.path,
        env_cfg,
        cfg.device,
        cfg.trust_remote_code,
        loop.n_action_steps,
        overrides,
        loop.steer_waypoint,
    )


def _run_wave(driver: Driver, envs: list[SocialNavEnv], seeds: list[int]) -> list[tuple[dict, object, float]]:
    """Run one episode per environment to its end; (metrics, episode log, policy s per step) each."""
    observations = [env.reset(seed=seed)[0] for env, seed in zip(envs, seeds, strict=True)]
    driver.reset()
    finished: list[tuple[dict, object] | None] = [None] * len(envs)
    policy_s, steps = 0.0, 0
    while any(f is None for f in finished):
        start = time.perf_counter()
        actions = driver.act(stack_observations(observations), envs)
        policy_s += time.perf_counter() - start
        steps += 1
        for i, env in enumerate(envs):
            if finished[i] is not None:
                continue  # a finished episode's last observation keeps the batch whole
            observations[i], _, terminated, truncated, info = env.step(actions[i])
            if terminated or truncated:
                finished[i] = info["social_metrics"], info["episode_log"]
    return [(metrics, log, policy_s / steps) for metrics, log in finished]


def check_counts(episodes: object, batch_size: object, where: str = "--closed_loop.") -> None:
    """Refuse, before anything runs, an episode count or batch out of CLOSED_LOOP_RANGES."""
    check_ranges({"episodes": episodes, "batch_size": batch_size}, CLOSED_LOOP_RANGES, where, EvalError)


def _episode_problem(record: dict) -> str | None:
    fields = {"seed": int, "metrics": dict, "policy_s_per_step": (int, float), "settings": dict}
    problem = missing_fields(record, fields)
    if problem is None and (missing := [m for m in HIGHER_IS_BETTER if m not in record["metrics"]]):
        problem = f"its metrics lack {missing}"
    return problem


def read_episodes(
    path: Path, settings: dict | None, fix: str = "use another --output_dir or delete it", repair: bool = True
) -> list[dict]:
    """The finished episodes of `path`, each checked: a torn last line is dropped (and redone), a row run
    with other `settings` (None: any), a seed twice or a line that is no episode is refused."""
    try:
        return read_log(
            path,
            unit="episode",
            check=_episode_problem,
            settings=settings,
            key=lambda row: row["seed"],
            describe=lambda seed: f"seed {seed}",
            fix=fix,
            repair=repair,
        )
    except JsonlLogError as err:
        raise EvalError(str(err)) from None


def _open_episodes(path: Path) -> TextIO:
    try:
        return open_for_append(path)
    except JsonlLogError as err:
        raise EvalError(str(err)) from None


def summarize(rows: list[dict], bootstrap: Bootstrap | None) -> dict[str, dict]:
    """Mean and 95 % interval over episodes of each metric (NaN values, e.g. time to goal of a failed
    episode, are left out and counted in `n`)."""
    summary = {}
    episodes = np.arange(len(rows))
    for name in HIGHER_IS_BETTER:
        values = np.array([float(row["metrics"][name]) for row in rows])
        valid = np.isfinite(values)
        summary[name] = {
            "mean": float(values[valid].mean()) if valid.any() else None,
            "ci": cluster_bootstrap_ci(values, episodes, bootstrap) if bootstrap else None,
            "n": int(valid.sum()),
        }
    return summary


def read_other(other_dir: Path, settings: dict) -> dict[int, dict]:
    """The episodes (by seed) of the run to compare with, checked before this one runs: they must exist and
    share this run's scene family and time limit (the same seeds then make the same episodes)."""
    path = other_dir / EPISODES_FILE
    if not path.is_file():
        raise EvalError(f"--compare_to={other_dir} has no {EPISODES_FILE}: not a closed-loop output.")
    # Another run's file: read, never rewritten.
    rows = read_episodes(path, None, fix=f"rerun the evaluation in {other_dir}", repair=False)
    same = {"task": settings["task"], "episode_time_s": settings["episode_time_s"]}
    for row in rows:
        if (theirs := {k: row["settings"].get(k) for k in same}) != same:
            raise EvalError(
                f"--compare_to={other_dir} ran seed {row['seed']} with {theirs}, this run with {same}: "
                "a paired comparison needs the same episodes."
            )
    return {row["seed"]: row for row in rows}


def compare(
    rows: list[dict], name: str, other_dir: Path, other: dict[int, dict], bootstrap: Bootstrap | None
) -> dict:
    """Paired differences (this - other) per metric over the seeds both runs share (`other`: by seed)."""
    summary = other_dir / METRICS_FILE
    other_name = json.loads(summary.read_text())["method"] if summary.is_file() else other_dir.name
    shared = [row for row in rows if row["seed"] in other]
    if not shared:
        raise EvalError(f"{other_dir} ran none of these seeds: a paired comparison needs the same episodes.")
    seeds = np.array([row["seed"] for row in shared])
    out = {}
    for metric, higher in HIGHER_IS_BETTER.items():
        a = np.array([float(row["metrics"][metric]) for row in shared])
        b = np.array([float(other[row["seed"]]["metrics"][metric]) for row in shared])
        difference = paired_difference(a, b, seeds, lower_is_better=not higher, bootstrap=bootstrap)
        out[metric] = difference.to_dict(name, other_name)
    return out


def _table(name: str, summary: dict) -> str:
    lines = [f"| metric | {name} | 95 % interval | n |", "|---|---|---|---|"]
    for metric, row in summary.items():
        mean = "—" if row["mean"] is None else f"{row['mean']:.3f}"
        ci = "—" if row["ci"] is None else f"[{row['ci'][0]:.3f}, {row['ci'][1]:.3f}]"
        lines.append(f"| {metric} | {mean} | {ci} | {row['n']} |")
    return "\n".join(lines) + "\n"


def evaluate_closed_loop(cfg: EvalConfig) -> dict:
    """Run `closed_loop.episodes` seeded episodes of `closed_loop.task` with one method; write and return its
    metrics."""
    if cfg.closed_loop.tasks is not None:
        raise EvalError(
            "several --closed_loop.tasks run through evaluate_closed_loop_tasks, one --closed_loop.task here."
        )
    check_counts(cfg.closed_loop.episodes, cfg.closed_loop.batch_size)
    cfg = replace(cfg, closed_loop=replace(cfg.closed_loop, task=cfg.closed_loop.task or DEFAULT_TASK))
    loop = cfg.closed_loop
    task_list([loop.task], "--closed_loop.task")
    out = Path(cfg.output_dir)
    settings = _settings(cfg)
    rows = read_episodes(out / EPISODES_FILE, settings)  # refused here, before anything runs or is removed
    other = read_other(Path(cfg.compare_to), settings) if cfg.compare_to else None
    out.mkdir(parents=True, exist_ok=True)
    remove_owned(out / METRICS_FILE, out)  # an earlier run's: written again once these episodes are in
    env_cfg = AutoTracesSocialNavEnv(task=loop.task, episode_time_s=loop.episode_time_s)
    driver = _make_driver(cfg, env_cfg)
    seeds = [loop.seed + k for k in range(loop.episodes)]
    todo = [s for s in seeds if s not in {row["seed"] for row in rows}]
    envs = [SocialNavEnv(**env_cfg.gym_kwargs) for _ in range(min(loop.batch_size, max(len(todo), 1)))]
    pictures = out / ROLLOUTS_DIR
    pictures.mkdir(exist_ok=True)
    bar = tqdm(total=len(seeds), initial=len(rows), unit="episode", desc=f"closed loop ({driver.name})")
    with _open_episodes(out / EPISODES_FILE) as sink, bar:
        for start in range(0, len(todo), len(envs)):
            wave = todo[start : start + len(envs)]
            results = _run_wave(driver, envs[: len(wave)], wave)
            for seed, (metrics, log, policy_s) in zip(wave, results, strict=True):
                row = {"seed": seed, "metrics": metrics, "policy_s_per_step": policy_s, "settings": settings}
                sink.write(json.dumps(row) + "\n")
                sink.flush()
                rows.append(row)
                title = f"{driver.name} · seed {seed} · {outcome(metrics)}"
                RolloutPicture.of(log, title).save(pictures / f"seed_{seed}.npz")
            bar.update(len(wave))
    rows = sorted((r for r in rows if r["seed"] in seeds), key=lambda r: r["seed"])
    # The first episodes that have a picture, whichever run drew them (a resumed run keeps the earlier ones).
    drawn = [pictures / f"seed_{s}.npz" for s in seeds if (pictures / f"seed_{s}.npz").is_file()]
    if drawn:
        plot_rollouts([RolloutPicture.load(path) for path in drawn[: loop.max_plots]], out / "rollouts.png")
    result = {
        "method": cfg.name or driver.name,
        "closed_loop": True,
        "task": loop.task,
        "episodes": len(rows),
        "seeds": [row["seed"] for row in rows],
        "episode_time_s": loop.episode_time_s,
        "n_action_steps": loop.n_action_steps,
        "policy_overrides": cfg.policy_overrides,
        "policy_s_per_step": float(np.mean([row["policy_s_per_step"] for row in rows])),
        "metrics": summarize(rows, cfg.bootstrap),
    }
    if cfg.compare_to:
        paired = compare(rows, result["method"], Path(cfg.compare_to), other, cfg.bootstrap)
        result["comparison"] = {"to": str(cfg.compare_to), "metrics": paired}
    (out / "metrics.md").write_text(_table(result["method"], result["metrics"]))
    write_atomic(out / METRICS_FILE, json.dumps(result, indent=2))
    logger.info("Wrote %s", out / METRICS_FILE)
    return result


def _task_config(cfg: EvalConfig, task: str) -> EvalConfig:
    """One family's run within a `--closed_loop.tasks` run: OUT/<task>, paired with OTHER/<task>."""
    return replace(
        cfg,
        closed_loop=replace(cfg.closed_loop, task=task, tasks=None),
        output_dir=str(Path(cfg.output_dir) / task),
        compare_to=str(Path(cfg.compare_to) / task) if cfg.compare_to else None,
    )


def summary_table(results: dict[str, dict], label: str = "task") -> str:
    """Markdown: one row per run (family or method) with the closed-loop table's metrics and intervals."""
    header = f"| {label} | episodes | s / step | " + " | ".join(name for _, name in TABLE_METRICS) + " |"
    lines = [header, "|" + "---|" * (len(TABLE_METRICS) + 3)]
    for name, result in results.items():
        cells = [cell(result["metrics"][metric]) for metric, _ in TABLE_METRICS]
        lines.append(
            f"| {name} | {result['episodes']} | {result['policy_s_per_step']:.3f} | "
            + " | ".join(cells)
            + " |"
        )
    return "\n".join(lines) + "\n"


def cell(row: dict) -> str:
    """A metric's mean with its 95 % interval, or a dash when no episode has a value."""
    if row["mean"] is None:
        return "—"
    ci = "" if row["ci"] is None else f" [{row['ci'][0]:.2f}, {row['ci'][1]:.2f}]"
    return f"{row['mean']:.2f}{ci}"


def evaluate_closed_loop_tasks(cfg: EvalConfig) -> dict:
    """`--closed_loop.tasks`: one block of `closed_loop.episodes` seeded episodes per scene family into
    OUT/<task>/, then OUT/summary.json and OUT/summary.md with every family's metrics. Every family's folder
    (and its `--compare_to` counterpart) is checked before the first episode runs."""
    loop = cfg.closed_loop
    if loop.task is not None:
        raise EvalError(f"give --closed_loop.task={loop.task} or --closed_loop.tasks={loop.tasks}, not both.")
    tasks = task_list(loop.tasks)
    check_counts(loop.episodes, loop.batch_size)
    for task in tasks:  # refused here, before any family runs
        sub = _task_config(cfg, task)
        settings = _settings(sub)
        read_episodes(Path(sub.output_dir) / EPISODES_FILE, settings, repair=False)
        if sub.compare_to:
            read_other(Path(sub.compare_to), settings)
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    remove_owned(out / SUMMARY_FILE, out)
    results = {task: evaluate_closed_loop(_task_config(cfg, task)) for task in tasks}
    method = next(iter(results.values()))["method"]
    summary = {"method": method, "closed_loop": True, "tasks": tasks, "results": results}
    (out / "summary.md").write_text(
        f"# `{method}` in closed loop on {', '.join(f'`{t}`' for t in tasks)}\n\n"
        f"Each family's own {loop.episodes} seeded episodes "
        f"(seeds {loop.seed}-{loop.seed + loop.episodes - 1}, "
        f"{loop.episode_time_s:g} s limit); means with 95 % bootstrap intervals over episodes; each family's "
        "files in its own folder.\n\n" + summary_table(results)
    )
    write_atomic(out / SUMMARY_FILE, json.dumps(summary, indent=2))
    logger.info("Wrote %s", out / SUMMARY_FILE)
    return summary


def read_runs(run_dir: Path) -> dict[int, dict]:
    """A finished closed-loop folder's episodes by seed (read, never rewritten)."""
    rows = read_episodes(
        run_dir / EPISODES_FILE, None, fix=f"rerun the evaluation in {run_dir}", repair=False
    )
    return {row["seed"]: row for row in rows}


def pair(run_dir: Path, other_dir: Path, bootstrap: Bootstrap | None) -> dict:
    """Paired differences (run - other) per metric over the seeds both folders ran, for runs of the same
    family and time limit (checked)."""
    rows = sorted(read_runs(run_dir).values(), key=lambda row: row["seed"])
    if not rows:
        raise EvalError(f"{run_dir} holds no episode to pair.")
    other = read_other(other_dir, rows[0]["settings"])
    name = json.loads((run_dir / METRICS_FILE).read_text())["method"]
    return compare(rows, name, other_dir, other, bootstrap)
