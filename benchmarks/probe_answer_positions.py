"""What the hidden state at each answer position of a `point` checkpoint holds, under teacher forcing.

`probe_point_head.py` reads the state the first waypoint is decoded from; this reads the state behind every
answer waypoint k = 1..T, as training sees it (the true waypoints fed). Per k, on the validation split:
the checkpoint's own PointHead (and on the train split it learned from, which shows memorising); "the
previous waypoint (the origin before the first) + the train split's mean step k", what continuing the
last fed point is worth; a ridge probe of step k (waypoint k minus the previous one) from the state; and a
ridge probe of the robot's last history waypoint. A head at the "previous + mean step" line learned to
continue the fed point and nothing else; a step probe below it says the state holds more of the context
than the head reads; a history probe near its mean says the history never reached position k. Probes are
fitted on the train split (penalty chosen on its last recordings).

    python benchmarks/probe_answer_positions.py --checkpoint=RUN/checkpoints/last/pretrained_model \
        --train_root=DATA/train --val_root=DATA/val --output=OUT/positions.json

Prints a Markdown table and writes the JSON (minutes on 2 cores: one forward per sample).
"""

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from probe_point_head import ProbeSplits, _l2, _probe, probe_loader
from tqdm import tqdm

from lerobot_autotraces.cli import command
from lerobot_autotraces.dataset_contract import STATE_KEY
from lerobot_autotraces.eval.predictors import PolicyPredictor
from lerobot_autotraces.geometry import split_state


@dataclass
class PositionProbeConfig(ProbeSplits):
    # T of the teacher-forced answers; samples with fewer real future steps are left out.
    horizon: int = 10
    # JSON written with the table's numbers.
    output: str = "outputs/probe_answer_positions.json"


def _teacher_forced_horizon(predictor: PolicyPredictor, horizon: int) -> None:
    """Make the prompt step write every training answer at T = `horizon` (it draws T per sample).

    The policy checks its prompts were built with its own settings, so its config says the same.
    """
    steps = [s for s in predictor.pre.steps if hasattr(s, "train_horizon_range")]
    if len(steps) != 1:
        raise ValueError("The checkpoint's preprocessor has no AutoTraces prompt step.")
    steps[0].train_horizon_range = predictor.policy.config.train_horizon_range = (horizon, horizon)


def _states(predictor: PolicyPredictor, root: str, cfg: PositionProbeConfig) -> dict[str, np.ndarray]:
    """Per sample and answer position: the hidden state, the head's waypoint, the truth and the fed one."""
    action_offsets = predictor.config.action_delta_indices
    loader = probe_loader(predictor, root, cfg.max_samples, cfg.batch_size, action_offsets)
    policy, model = predictor.policy, predictor.policy.model
    rows: dict[str, list[np.ndarray]] = {k: [] for k in ("hidden", "head", "truth", "previous", "last")}
    episodes = []
    for batch in tqdm(loader, desc=f"positions {Path(root).name}"):
        encoded = predictor.pre(batch)
        inputs = policy._model_inputs(encoded)
        with torch.no_grad():
            hidden = model.hidden_states(inputs).float()
        state = batch[STATE_KEY].float()
        state = state[:, -1] if state.dim() == 3 else state
        history, _ = split_state(state, model.config.history_length)
        mask = inputs["target_mask"]
        for i in torch.nonzero(mask.sum(1) == cfg.horizon)[:, 0].tolist():
            truth = inputs["point_targets"][i][mask[i]].float()
            with torch.no_grad():
                head = model.point_head(hidden[i][mask[i]])
            rows["hidden"].append(hidden[i][mask[i]].numpy())
            rows["head"].append(head.numpy())
            rows["truth"].append(truth.numpy())
            # The robot is at the origin now: the first waypoint's previous one is the origin.
            rows["previous"].append(torch.cat([torch.zeros(1, 2), truth[:-1]]).numpy())
            rows["last"].append(history[i, -1].numpy())
            episodes.append(int(batch["episode_index"][i]))
    if not episodes:
        raise ValueError(f"No sample of {root} has {cfg.horizon} real future steps.")
    out = {k: np.stack(v) for k, v in rows.items()}
    out["episode"] = np.array(episodes)
    return out


def _at(split: dict, k: int) -> dict[str, np.ndarray]:
    """The probe's view of answer position k: its state, its step and the history's last waypoint."""
    return {
        "hidden": split["hidden"][:, k],
        "step": split["truth"][:, k] - split["previous"][:, k],
        "last": split["last"],
        "episode": split["episode"],
    }


@command("probe_answer_positions")
def main(cfg: PositionProbeConfig) -> None:
    predictor = PolicyPredictor(cfg.checkpoint)
    coordinates = predictor.config.point_coordinates
    if coordinates != "metres":
        raise ValueError(f"The probe reads metre waypoints; this checkpoint decodes {coordinates!r}.")
    _teacher_forced_horizon(predictor, cfg.horizon)
    train = _states(predictor, cfg.train_root, cfg)
    val = _states(predictor, cfg.val_root, cfg)
    mean_step = (train["truth"] - train["previous"]).mean(0)
    last_history_mean = _l2(train["last"].mean(0, keepdims=True), val["last"])
    positions = []
    for k in range(cfg.horizon):
        step_probe, _ = _probe(_at(train, k), _at(val, k), "step")
        last_probe, _ = _probe(_at(train, k), _at(val, k), "last")
        truth = val["truth"][:, k]
        positions.append(
            {
                "k": k + 1,
                "point_head": _l2(val["head"][:, k], truth),
                "point_head_on_train": _l2(train["head"][:, k], train["truth"][:, k]),
                "previous_plus_mean_step": _l2(val["previous"][:, k] + mean_step[k], truth),
                "previous_plus_step_probe": step_probe,
                "last_history_probe": last_probe,
                "last_history_mean": last_history_mean,
            }
        )
    result = {
        "checkpoint": cfg.checkpoint,
        "horizon": cfg.horizon,
        "samples": {"train": len(train["truth"]), "val": len(val["truth"])},
        "teacher_forced_l2": positions,
    }
    Path(cfg.output).parent.mkdir(parents=True, exist_ok=True)
    Path(cfg.output).write_text(json.dumps(result, indent=2))
    print(
        "| k | own head (train split) | previous + mean step | previous + step probe "
        "| last history: probe / mean |"
    )
    print("|---|---|---|---|---|")
    for row in positions:
        print(
            f"| {row['k']} | {row['point_head']:.3f} ({row['point_head_on_train']:.3f}) | "
            f"{row['previous_plus_mean_step']:.3f} | "
            f"{row['previous_plus_step_probe']:.3f} | {row['last_history_probe']:.3f} / "
            f"{row['last_history_mean']:.3f} |"
        )


if __name__ == "__main__":
    main()
