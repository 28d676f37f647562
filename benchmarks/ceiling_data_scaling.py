"""How the two ceilings grow with the number of training recordings, on one fixed validation split.

The state ceiling (history and goal) and the privileged-perception ceiling (those and what the simulator
knew of each frame) are fitted on the first k recordings of a world's train split, for several k, and
scored on all of its validation split (L2 over the T waypoints, best validation point kept, as the
suites fit them). A ceiling that stops improving with k is limited by its inputs; one that keeps
improving is limited by the data, and so is every learned method trained on fewer recordings.

    python benchmarks/ceiling_data_scaling.py --episodes=56 --output_dir=outputs/ceiling_scaling

Writes OUT/ceiling_scaling.json and prints a Markdown table (minutes on 2 cores; the world is generated
once and reused).
"""

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_autotraces.ceilings.ceiling_fit import CeilingFitConfig, fit_state_mlp, future_pairs
from lerobot_autotraces.ceilings.privileged_ceiling import privileged_features
from lerobot_autotraces.ceilings.privileged_perception import PERCEPTION_WIDTH
from lerobot_autotraces.cli import command
from lerobot_autotraces.eval.configuration_eval import DatasetRef
from lerobot_autotraces.world.configuration_synthetic import SyntheticDataSpec
from lerobot_autotraces.world.synthetic_data import prepare_synthetic_data


def _inputs(ref: DatasetRef, horizon: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(state + perception (N, W + P), futures (N, T, 2), episode of each row (N,))."""
    states, futures, indices = future_pairs(ref.root, ref.repo_id, horizon)
    features = privileged_features(ref.root, ref.repo_id)
    table = LeRobotDataset(ref.repo_id, root=ref.root).hf_dataset.select_columns(["index", "episode_index"])
    table = table.with_format("numpy")[:]
    episode_of = dict(zip(table["index"].tolist(), table["episode_index"].tolist(), strict=True))
    inputs = np.concatenate([states, np.stack([features[int(i)] for i in indices])], 1)
    return inputs, futures, np.array([episode_of[int(i)] for i in indices])


@dataclass
class CeilingScalingConfig:
    # Recordings of the training families' world.
    episodes: int = 56
    # Waypoints predicted (T).
    horizon: int = 10
    # Train recordings per fit, comma-separated (`all`: the whole train split).
    counts: str = "4,8,16,all"
    # Folder of the world, its conversion and ceiling_scaling.json.
    output_dir: str = "outputs/ceiling_scaling"


@command("ceiling_data_scaling")
def main(args: CeilingScalingConfig) -> None:
    out = Path(args.output_dir)
    spec = SyntheticDataSpec(episodes=args.episodes, held_out_episodes=1, val_fraction=0.15, annotate=False)
    data = prepare_synthetic_data(spec, out, repo_prefix="ceiling_scaling")
    train = _inputs(DatasetRef(root=str(data.train), repo_id="ceiling_scaling/train"), args.horizon)
    val = _inputs(DatasetRef(root=str(data.val), repo_id="ceiling_scaling/val"), args.horizon)
    state_width = train[0].shape[1] - PERCEPTION_WIDTH
    episodes = sorted(set(train[2].tolist()))
    counts = [len(episodes) if c == "all" else int(c) for c in args.counts.split(",")]
    rows = []
    for count in counts:
        rows_in = np.isin(train[2], episodes[:count])
        for name, width in (("state", state_width), ("privileged", None)):
            fit_train = (train[0][rows_in, :width], train[1][rows_in])
            _, curve = fit_state_mlp(fit_train, (val[0][:, :width], val[1]), CeilingFitConfig())
            best = min(curve, key=lambda point: point["val_L2"])
            rows.append({"ceiling": name, "recordings": count, "samples": int(rows_in.sum()), **best})
            print(json.dumps(rows[-1]), flush=True)
    report = {
        "episodes": args.episodes,
        "horizon": args.horizon,
        "validation_recordings": len(set(val[2].tolist())),
        "validation_samples": len(val[0]),
        "rows": rows,
    }
    (out / "ceiling_scaling.json").write_text(json.dumps(report, indent=2) + "\n")
    samples, recordings = report["validation_samples"], report["validation_recordings"]
    print(f"\nValidation: {samples} samples of {recordings} recordings")
    print("| ceiling | train recordings | train samples | best val L2 (m) | at step | train L2 there (m) |")
    print("|---|---|---|---|---|---|")
    for row in rows:
        print(
            f"| {row['ceiling']} | {row['recordings']} | {row['samples']} | {row['val_L2']:.3f} | "
            f"{row['step']} | {row['train_L2']:.3f} |"
        )


if __name__ == "__main__":
    main()
