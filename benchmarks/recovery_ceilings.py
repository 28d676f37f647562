"""Do recovery recordings help a policy drive? Both ceilings, fitted on a plain world and on the same world
recorded with recovery (starts off the route, DART-style pushes the planner corrects), drive the same
validation seeds of the trained families.

The ceilings are the cheap judge: fitted in seconds and driven in minutes, they show whether recordings
hold what closed loop asks before a VLM is trained on them. The seeds are validation seeds (5000 on, as the
suites' closed-loop learning curves), never a suite's reported ones.

    python benchmarks/recovery_ceilings.py --episodes=56 --recovery.start_offset_m=1 \
        --recovery.start_yaw_deg=30 --output_dir=outputs/recovery_ceilings

Writes OUT/recovery_ceilings.json and prints a Markdown table (about 30 min on 2 cores: two worlds, their
conversion, four fits and five closed-loop runs; `--plain_raw` reuses a plain world already generated with
the same episodes and seed, e.g. a suite's raw/scenes).
"""

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from lerobot_autotraces.ceilings.ceiling_fit import CeilingFitConfig, is_ceiling, load_ceiling, save_ceiling
from lerobot_autotraces.ceilings.privileged_ceiling import fit_privileged_ceiling
from lerobot_autotraces.ceilings.state_ceiling import fit_ceiling
from lerobot_autotraces.cli import command
from lerobot_autotraces.eval.closed_loop import EPISODES_FILE, evaluate_closed_loop_tasks, task_list
from lerobot_autotraces.eval.configuration_eval import ClosedLoopConfig, DatasetRef, EvalConfig, PolicyRef
from lerobot_autotraces.eval.metrics import paired_difference
from lerobot_autotraces.world.recovery import RecoverySettings
from lerobot_autotraces.world.synthetic_data import convert_world, record_world

WORLDS = ("plain", "recovery")
CEILINGS = {"state": fit_ceiling, "privileged": fit_privileged_ceiling}
REFERENCES = ("straight_to_goal",)


def _dataset(raw: Path, out: Path, name: str, args, recovery: RecoverySettings) -> Path:
    """The world's recordings under `raw` (generated unless present) converted into OUT/data/<name>."""
    record_world(raw, args.families, args.episodes, args.world_seed, args.workers, recovery)
    data = out / "data" / name
    splits = {"test_fraction": 0.25, "val_fraction": 0.15}
    convert_world(raw, data, f"recovery_ceilings/{name}", args.world_seed, args.workers, **splits)
    return data


def _ceiling(data: Path, folder: Path, kind: str, horizon: int) -> dict:
    """Fit (once) the `kind` ceiling on the world's train split at its best validation point."""
    if not is_ceiling(folder):
        train, val = (DatasetRef(root=str(data / split), repo_id=f"x/{split}") for split in ("train", "val"))
        save_ceiling(folder, CEILINGS[kind](train, val, horizon, CeilingFitConfig(), f"{kind}_ceiling"))
    fit = load_ceiling(folder).fit
    best = min(fit["curve"], key=lambda point: point["val_L2"])
    return {"train_samples": fit["train_samples"], "val_L2": best["val_L2"], "train_L2": best["train_L2"]}


@dataclass
class ValidationDrive:
    """Where every fitted ceiling drives: the same validation seeds of the trained families."""

    # Closed-loop families (comma-separated).
    tasks: str = "corridor,plaza,street"
    # Episodes per family.
    episodes: int = 16
    # First seed (validation seeds, never a suite's reported ones).
    seed: int = 5000
    # An episode is truncated after this long (s).
    episode_time_s: float = 120.0


def drive(
    out: Path, on: ValidationDrive, policy: str | None = None, baseline: str | None = None, steer: int = 1
) -> dict:
    """One method (a ceiling folder or a reference) driven on `on`'s episodes into `out` (resumable),
    steering towards predicted waypoint `steer`."""
    cfg = EvalConfig(
        closed_loop=ClosedLoopConfig(
            tasks=on.tasks,
            episodes=on.episodes,
            seed=on.seed,
            episode_time_s=on.episode_time_s,
            steer_waypoint=steer,
        ),
        policy=PolicyRef(path=policy),
        baseline=baseline,
        output_dir=str(out),
    )
    return evaluate_closed_loop_tasks(cfg)["results"]


def episode_success(folder: Path, tasks: list[str]) -> np.ndarray:
    """Success of every episode, family by family, in seed order."""
    rows = []
    for task in tasks:
        episodes = [json.loads(line) for line in (folder / task / EPISODES_FILE).read_text().splitlines()]
        rows += [float(r["metrics"]["success"]) for r in sorted(episodes, key=lambda r: r["seed"])]
    return np.array(rows)


@dataclass
class RecoveryCeilingsConfig:
    # Recordings per world.
    episodes: int = 56
    # Scene families recorded (comma-separated).
    families: str = "corridor,plaza,street"
    # Seed of both worlds and their splits.
    world_seed: int = 0
    # Worker processes of the worlds and their conversion.
    workers: int = 2
    # The recovery world's settings, as autotraces-world's --recovery.* (at least one must be set).
    recovery: RecoverySettings = field(default_factory=RecoverySettings)
    # Waypoints predicted (T).
    horizon: int = 10
    # Where every ceiling drives.
    drive: ValidationDrive = field(default_factory=ValidationDrive)
    # An existing plain world (the same episodes and seed) to reuse, e.g. a suite's raw/scenes.
    plain_raw: str | None = None
    # Folder of the worlds, the fits, the closed-loop runs and recovery_ceilings.json.
    output_dir: str = "outputs/recovery_ceilings"


@command("recovery_ceilings", bad_input=(ValueError,))
def main(args: RecoveryCeilingsConfig) -> None:
    out, recovery = Path(args.output_dir), args.recovery
    if not recovery.active:
        raise ValueError("set the recovery world's --recovery.* (e.g. --recovery.start_offset_m=1)")
    plain = Path(args.plain_raw) if args.plain_raw else out / "raw" / "plain"
    raws = {"plain": plain, "recovery": out / "raw" / "recovery"}
    tasks = task_list(args.drive.tasks)
    rows, closed = [], out / "closed"
    for reference in REFERENCES:
        drive(closed / reference, args.drive, baseline=reference)
    for world in WORLDS:
        settings = recovery if world == "recovery" else RecoverySettings()
        data = _dataset(raws[world], out, world, args, settings)
        for kind in CEILINGS:
            folder = out / "ceilings" / world / kind
            row = {"world": world, "ceiling": kind, **_ceiling(data, folder, kind, args.horizon)}
            results = drive(closed / world / kind, args.drive, policy=str(folder))
            row["success"] = {task: results[task]["metrics"]["success"]["mean"] for task in tasks}
            row["success_all"] = float(episode_success(closed / world / kind, tasks).mean())
            rows.append(row)
            print(json.dumps(row), flush=True)
    paired = {}
    for kind in CEILINGS:
        a, b = (episode_success(closed / world / kind, tasks) for world in ("recovery", "plain"))
        d = paired_difference(a, b, np.arange(len(a)), lower_is_better=False)
        paired[kind] = {"mean": d.mean, "ci": d.ci, "beats": d.beats}
    references = {r: float(episode_success(closed / r, tasks).mean()) for r in REFERENCES}
    report = {"settings": asdict(args), "rows": rows, "paired": paired}
    report["references"] = references
    (out / "recovery_ceilings.json").write_text(json.dumps(report, indent=2) + "\n")
    print(f"\nClosed loop: {args.drive.episodes} episodes per family of {tasks} from seed {args.drive.seed}")
    header = " | ".join(tasks)
    print(f"| world | ceiling | train samples | val L2@T (own val split) | success {header} | all |")
    print("|---|---|---|---|" + "---|" * (len(tasks) + 1))
    for row in rows:
        cells = " | ".join(f"{row['success'][t]:.2f}" for t in tasks)
        print(
            f"| {row['world']} | {row['ceiling']} | {row['train_samples']} | {row['val_L2']:.3f} | {cells} "
            f"| {row['success_all']:.2f} |"
        )
    for name, value in references.items():
        print(f"| reference | {name} | - | - | " + " | ".join("" for _ in tasks) + f" | {value:.2f} |")
    for kind, d in paired.items():
        print(f"recovery - plain, {kind}: {d['mean']:+.3f} [{d['ci'][0]:+.3f}, {d['ci'][1]:+.3f}]")


if __name__ == "__main__":
    main()
