"""Does steering towards a later predicted waypoint (pure pursuit) keep a ceiling on its way?

Each step a closed-loop driver goes one step towards its first predicted waypoint, as the recorded actions
do; small sideways errors then turn the robot by twice their angle and compound. Steering along the arc
through a later waypoint (`autotraces-eval --closed_loop.steer_waypoint`) turns less for the same offset.
Every fitted ceiling given drives the same validation seeds (5000 on) once per look-ahead waypoint, paired
against steering at the first.

    python benchmarks/steer_ceilings.py --ceilings=outputs/dagger_ceilings/privileged/round_0 \
        --steer_waypoints=1,2,3,5 --output_dir=outputs/steer_ceilings

Writes OUT/steer_ceilings.json (rewritten after every drive; drives already made, under OUT/<ceiling>/, are
reused) and prints a Markdown table.
"""

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from recovery_ceilings import ValidationDrive, drive, episode_success

from lerobot_autotraces.cli import command
from lerobot_autotraces.eval.closed_loop import EPISODES_FILE, task_list
from lerobot_autotraces.eval.metrics import paired_difference
from lerobot_autotraces.utils.jsonl_log import write_atomic


@dataclass
class SteerCeilingsConfig:
    # Fitted ceiling folders (comma-separated).
    ceilings: str = "outputs/dagger_ceilings/privileged/round_0"
    # Look-ahead waypoints to steer towards (comma-separated; 1, the first, is the reference).
    steer_waypoints: str = "1,2,3,5"
    # Where every ceiling drives.
    drive: ValidationDrive = field(default_factory=ValidationDrive)
    # Folder of the closed-loop runs and steer_ceilings.json.
    output_dir: str = "outputs/steer_ceilings"


def _row(ceiling: str, steer: int, closed: Path, success: np.ndarray, first: np.ndarray, families) -> dict:
    lengths = []
    for task in families:
        episodes = (closed / task / EPISODES_FILE).read_text().splitlines()
        lengths += [json.loads(line)["metrics"]["time_s"] for line in episodes]
    d = paired_difference(success, first, np.arange(len(first)), lower_is_better=False)
    return {
        "ceiling": ceiling,
        "steer_waypoint": steer,
        "success": float(success.mean()),
        "successes": int(success.sum()),
        "median_episode_s": float(np.median(lengths)),
        "minus_first": {"mean": d.mean, "ci": d.ci},
    }


def _folder_name(ceiling: str) -> str:
    """Its drives' folder: the path's last two parts, readable, and a digest of the whole path, so two
    checkpoints that both end in `checkpoints/last/pretrained_model` never reuse each other's drives."""
    path = Path(ceiling).resolve()
    digest = hashlib.sha256(str(path).encode()).hexdigest()[:8]
    return f"{path.parent.name}_{path.name}_{digest}"


@command("steer_ceilings", bad_input=(ValueError,))
def main(args: SteerCeilingsConfig) -> None:
    out, families = Path(args.output_dir), task_list(args.drive.tasks)
    steers = [int(k) for k in args.steer_waypoints.split(",")]
    steers = [1, *(k for k in steers if k != 1)]
    rows = []
    for ceiling in args.ceilings.split(","):
        name = _folder_name(ceiling)
        first = None
        for steer in steers:
            closed = out / name / f"steer_{steer}"
            drive(closed, args.drive, policy=ceiling, steer=steer)
            success = episode_success(closed, families)
            first = success if first is None else first
            rows.append(_row(ceiling, steer, closed, success, first, families))
            print(json.dumps(rows[-1]), flush=True)
            report = {"settings": asdict(args), "rows": rows}
            write_atomic(out / "steer_ceilings.json", json.dumps(report, indent=2))
    print(f"\nClosed loop: {args.drive.episodes} validation episodes per family of {families}")
    print("| ceiling | steer waypoint | successes | median episode (s) | success minus the first's |")
    print("|---|---|---|---|---|")
    for row in rows:
        d = row["minus_first"]
        cells = [row["ceiling"], row["steer_waypoint"], row["successes"], f"{row['median_episode_s']:.1f}"]
        interval = f"{d['mean']:+.3f} [{d['ci'][0]:+.3f}, {d['ci'][1]:+.3f}]"
        print("| " + " | ".join(str(c) for c in cells) + f" | {interval} |")


if __name__ == "__main__":
    main()
