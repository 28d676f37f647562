"""L2 of the demo's `point` and ACT per training seed (the demo's own run is seed 1000), written as seeds.md.

Usage, from the repository root: python docs/results/demo_seeds/summarize.py [DEMO_DIR] [SEEDS_DIR]
"""

import csv
import statistics
import sys
from pathlib import Path

from lerobot_autotraces.eval.metrics import compare_predictions
from lerobot_autotraces.suites.claims import paired_verdict

demo = Path(sys.argv[1] if len(sys.argv) > 1 else "/tmp/demo_run")
seeds_dir = Path(sys.argv[2] if len(sys.argv) > 2 else "outputs/demo_seeds")
DEMO_NAMES = {"point": "autotraces-point", "act": "act"}


def eval_dir(method: str, seed: int, test: str) -> Path:
    """Where `method` trained with `seed` was evaluated on `test` (seed 1000: in the demo's own folder)."""
    if seed == 1000:
        return demo / "eval" / test / DEMO_NAMES[method]
    return seeds_dir / "eval" / f"{method}-{seed}" / test


trained_seeds = sorted({1000, *(int(f.name.rsplit("-", 1)[1]) for f in seeds_dir.glob("eval/*-*"))})
rows = []
for method in DEMO_NAMES:
    for test in ("held_out_split", "held_out_scene"):
        runs = {seed: eval_dir(method, seed, test) / "metrics.csv" for seed in trained_seeds}
        runs = {seed: path for seed, path in runs.items() if path.is_file()}
        for horizon in ("5", "8", "10"):
            values = {}
            for seed, path in runs.items():
                with open(path) as f:
                    row = next(r for r in csv.DictReader(f) if r["horizon"] == horizon)
                values[seed] = float(row["L2"])
            spread = max(values.values()) - min(values.values())
            std = statistics.stdev(values.values()) if len(values) > 1 else float("nan")
            rows.append((method, test, horizon, values, spread, std))
seeds = sorted({s for *_, values, _, _ in rows for s in values})
lines = [
    "# The demo's `point` and ACT per lerobot-train seed",
    "",
    "L2 (m) on the demo's 24 samples per test set; seed 1000 is the demo's own run, the others the same",
    "recipe and data with `--seed` changed (docs/results/demo_seeds/run.sh).",
    "",
    "| method | test set | T | " + " | ".join(f"seed {s}" for s in seeds) + " | max - min | std |",
    "|---" * (len(seeds) + 5) + "|",
]
for method, test, horizon, values, spread, std in rows:
    cells = " | ".join(f"{values[s]:.3f}" if s in values else "-" for s in seeds)
    lines.append(f"| {method} | {test} | {horizon} | {cells} | {spread:.3f} | {std:.3f} |")
out = Path(__file__).with_name("seeds.md")
out.write_text("\n".join(lines) + "\n")
print(out.read_text())

# Paired verdicts of each seed's `point` against constant velocity (the demo's) and that seed's ACT.
lines = [
    "",
    "Paired differences (`point` minus the other, L2 at T = 5 / 8 / 10, 95 % bootstrap interval over",
    "recordings; verdict: holds where the interval is below zero):",
    "",
    "| seed | test set | against | T=5 | T=8 | T=10 |",
    "|---|---|---|---|---|---|",
]
for seed in seeds:
    for test in ("held_out_split", "held_out_scene"):
        point, act = eval_dir("point", seed, test), eval_dir("act", seed, test)
        for label, other in (("constant velocity", demo / "eval" / test / "constant_velocity"), ("ACT", act)):
            if not ((point / "predictions.npz").is_file() and (other / "predictions.npz").is_file()):
                continue
            paired = compare_predictions(point, other, names=("point", label))
            cells = []
            for horizon in ("5", "8", "10"):
                d = paired[horizon]["L2"]
                low, high = d["difference_ci"]
                cells.append(f"{d['difference']:+.2f} [{low:+.2f}, {high:+.2f}] {paired_verdict(d)}")
            lines.append(f"| {seed} | {test} | {label} | " + " | ".join(cells) + " |")
with open(out, "a") as f:
    f.write("\n".join(lines) + "\n")
print("\n".join(lines))
