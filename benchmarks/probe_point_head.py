"""How much of the first answer waypoint the hidden state the PointHead reads already holds.

A `point` checkpoint decodes its first waypoint from one hidden state: the question's last fed `<point>`
with `--policy.answer_opening_waypoints`, else `<point_start>`. A ridge probe on that state is fitted on the
train split (its penalty chosen on the split's last recordings) and scored on the validation split, beside
the checkpoint's own PointHead, the train split's mean first step and constant velocity. A second probe
reads the robot's last history waypoint back from the same state, and new PointHeads (with and without
`point_head_input_norm`) are trained on the fixed states at the suites' budget and to convergence. Probe
near the truth and head near the mean: the state carries what is needed and the head is what has not
learned it. Probe near the mean too: the context never reaches that state.

    python benchmarks/probe_point_head.py --checkpoint=RUN/checkpoints/last/pretrained_model \
        --train_root=DATA/train --val_root=DATA/val --output=OUT/probe.json [--features=OUT/states.npz]
    python benchmarks/probe_point_head.py --from_features=OUT/states.npz --output=OUT/probe.json

Prints a Markdown table and writes the JSON (minutes on 2 cores: one forward per sample).
"""

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.utils.collate import lerobot_collate_fn
from tqdm import tqdm

from lerobot_autotraces.cli import command
from lerobot_autotraces.dataset_contract import ACTION_KEY, STATE_KEY
from lerobot_autotraces.eval.baselines import constant_velocity
from lerobot_autotraces.eval.predictors import PolicyPredictor
from lerobot_autotraces.geometry import compose_actions, split_state
from lerobot_autotraces.model.point_modules import PointHead
from lerobot_autotraces.prompting.batch_keys import QUESTION_PREFIX

PENALTIES = (1e-2, 1e-1, 1.0, 10.0, 100.0, 1000.0)


@dataclass
class ProbeSplits:
    """The checkpoint and the two splits every probe reads."""

    # `point` checkpoint (its pretrained_model folder).
    checkpoint: str = ""
    # Split whose hidden states fit the probes.
    train_root: str = ""
    # Split they are scored on.
    val_root: str = ""
    # Samples per split at most (spread evenly).
    max_samples: int = 400
    # Samples per forward pass.
    batch_size: int = 8


@dataclass
class ProbeConfig(ProbeSplits):
    # T the question asks for (a checkpoint trained on T = 5..10 is asked within that range).
    horizon: int = 1
    # JSON written with the table's numbers.
    output: str = "outputs/probe_point_head.json"
    # Also save the states and targets of both splits here (.npz); None = do not.
    features: str | None = None
    # Read the states from such a file instead of running the checkpoint.
    from_features: str | None = None


def probe_loader(
    predictor: PolicyPredictor, root: str, max_samples: int, batch_size: int, action_offsets: list[int]
) -> torch.utils.data.DataLoader:
    """At most `max_samples` samples of the split, spread evenly, with the checkpoint's frames and the
    actions at `action_offsets` (steps)."""
    meta = LeRobotDatasetMetadata(f"probe/{Path(root).name}", root=root)
    offsets = predictor.observation_delta_indices or [0]
    timestamps = {k: [d / meta.fps for d in offsets] for k in meta.features if k.startswith("observation.")}
    timestamps[ACTION_KEY] = [d / meta.fps for d in action_offsets]
    dataset = LeRobotDataset(f"probe/{Path(root).name}", root=root, delta_timestamps=timestamps)
    indices = np.linspace(0, len(dataset) - 1, min(max_samples, len(dataset))).round().astype(int)
    return torch.utils.data.DataLoader(
        torch.utils.data.Subset(dataset, indices.tolist()),
        batch_size=batch_size,
        collate_fn=lerobot_collate_fn,
    )


def _states(predictor: PolicyPredictor, root: str, cfg: ProbeConfig) -> dict[str, np.ndarray]:
    """Per sample: the hidden state the first waypoint is decoded from, the head's waypoint, the truth."""
    loader = probe_loader(predictor, root, cfg.max_samples, cfg.batch_size, [0])
    policy, model = predictor.policy, predictor.policy.model
    rows: dict[str, list[np.ndarray]] = {k: [] for k in ("hidden", "head", "truth", "last", "cv", "episode")}
    for batch in tqdm(loader, desc=f"probe {Path(root).name}"):
        size = batch[STATE_KEY].shape[0]
        encoded = predictor.pre({**batch, "info": {"horizon": torch.full((size,), cfg.horizon)}})
        inputs = policy._model_inputs(encoded, QUESTION_PREFIX)
        if not bool((inputs["input_ids"][:, -1] == model.token_ids.point).all()):
            inputs = _with_point_start(inputs, model.token_ids.start)
        with torch.no_grad():
            hidden = model.hidden_states(inputs)[:, -1].float()
            head = model.point_head(hidden)
        state = batch[STATE_KEY].float()
        state = state[:, -1] if state.dim() == 3 else state
        history, goal = split_state(state, model.config.history_length)
        rows["hidden"].append(hidden.numpy())
        rows["head"].append(head.numpy())
        rows["truth"].append(compose_actions(batch[ACTION_KEY].float())[:, 0, :2].numpy())
        rows["last"].append(history[:, -1].numpy())
        rows["cv"].append(constant_velocity(history.numpy(), goal.numpy(), 1)[:, 0])
        rows["episode"].append(batch["episode_index"].numpy())
    return {k: np.concatenate(v) for k, v in rows.items()}


def _with_point_start(inputs: dict, start: int) -> dict:
    """The question followed by `<point_start>`, which a well-formed answer writes first."""
    out = dict(inputs)
    size = inputs["input_ids"].shape[0]
    out["input_ids"] = torch.cat([inputs["input_ids"], torch.full((size, 1), start)], dim=1)
    out["attention_mask"] = torch.cat(
        [inputs["attention_mask"], torch.ones(size, 1, dtype=torch.long)], dim=1
    )
    for key in ("point_values", "point_times", "point_targets"):
        out[key] = torch.cat([inputs[key], torch.zeros(size, 1, 2)], dim=1)
    for key in ("point_input_mask", "target_mask"):
        out[key] = torch.cat([inputs[key], torch.zeros(size, 1, dtype=torch.bool)], dim=1)
    out["point_times_known"] = torch.cat(
        [inputs["point_times_known"], torch.zeros(size, 1, 2, dtype=torch.bool)], 1
    )
    return out


def _ridge(x: np.ndarray, y: np.ndarray, penalty: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    mean, scale = x.mean(0), x.std(0) + 1e-6
    z = (x - mean) / scale
    weights = np.linalg.solve(z.T @ z + penalty * np.eye(z.shape[1]), z.T @ (y - y.mean(0)))
    return mean, scale, np.concatenate([weights, y.mean(0)[None]])


def _apply(fit: tuple, x: np.ndarray) -> np.ndarray:
    mean, scale, weights = fit
    return ((x - mean) / scale) @ weights[:-1] + weights[-1]


def _probe(train: dict, val: dict, target: str) -> tuple[float, float]:
    """Validation L2 of a ridge probe for `target`, with its penalty chosen on the train's last recordings."""
    episodes = np.unique(train["episode"])
    held = np.isin(train["episode"], episodes[-max(1, len(episodes) // 4) :])
    scores = []
    for penalty in PENALTIES:
        fit = _ridge(train["hidden"][~held], train[target][~held], penalty)
        scores.append(_l2(_apply(fit, train["hidden"][held]), train[target][held]))
    penalty = PENALTIES[int(np.argmin(scores))]
    return _l2(_apply(_ridge(train["hidden"], train[target], penalty), val["hidden"]), val[target]), penalty


def _l2(predicted: np.ndarray, truth: np.ndarray) -> float:
    return float(np.linalg.norm(predicted - truth, axis=-1).mean())


def _fresh_head(train: dict, val: dict, input_norm: bool, steps: int, batch: int, lr: float) -> float:
    """Validation L2 of a new PointHead trained with L1 on the fixed train states (seed 0)."""
    torch.manual_seed(0)
    x, y = torch.from_numpy(train["hidden"]), torch.from_numpy(train["truth"])
    head = PointHead(x.shape[1], 1024, input_norm=input_norm)
    optimizer = torch.optim.AdamW(head.parameters(), lr=lr)
    for _ in range(steps):
        rows = torch.randint(0, len(x), (batch,))
        loss = (head(x[rows]) - y[rows]).abs().sum(-1).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        return _l2(head(torch.from_numpy(val["hidden"])).numpy(), val["truth"])


# (name, steps, batch, learning rate): the suites' stage-2 budget and rate of the point modules, and a fit
# run to convergence.
HEAD_BUDGETS = (("100 x 2, lr 3e-3", 100, 2, 3e-3), ("2000 x 32, lr 3e-4", 2000, 32, 3e-4))


def _load_features(path: str) -> tuple[dict, dict]:
    saved = np.load(path)
    split = {name: {} for name in ("train", "val")}
    for key in saved.files:
        name, field = key.split("_", 1)
        split[name][field] = saved[key]
    return split["train"], split["val"]


@command("probe_point_head")
def main(cfg: ProbeConfig) -> None:
    if cfg.from_features:
        train, val = _load_features(cfg.from_features)
    else:
        predictor = PolicyPredictor(cfg.checkpoint)
        train = _states(predictor, cfg.train_root, cfg)
        val = _states(predictor, cfg.val_root, cfg)
    if cfg.features:
        np.savez(
            cfg.features,
            **{f"{split}_{k}": v for split, d in (("train", train), ("val", val)) for k, v in d.items()},
        )
    step_probe, step_penalty = _probe(train, val, "truth")
    last_probe, last_penalty = _probe(train, val, "last")
    result = {
        "checkpoint": cfg.checkpoint,
        "samples": {"train": len(train["truth"]), "val": len(val["truth"])},
        "first_waypoint_l2": {
            "probe": step_probe,
            "point_head": _l2(val["head"], val["truth"]),
            "train_mean_step": _l2(train["truth"].mean(0, keepdims=True), val["truth"]),
            "constant_velocity": _l2(val["cv"], val["truth"]),
        },
        "fresh_head_l2": {
            f"{'normed' if norm else 'plain'}, {name}": _fresh_head(train, val, norm, steps, batch, lr)
            for norm in (False, True)
            for name, steps, batch, lr in HEAD_BUDGETS
        },
        "spread": {
            "truth": float(np.linalg.norm(val["truth"].std(0))),
            "point_head": float(np.linalg.norm(val["head"].std(0))),
        },
        "last_history_waypoint_l2": {
            "probe": last_probe,
            "train_mean": _l2(train["last"].mean(0, keepdims=True), val["last"]),
        },
        "penalties": {"first_waypoint": step_penalty, "last_history_waypoint": last_penalty},
    }
    Path(cfg.output).parent.mkdir(parents=True, exist_ok=True)
    Path(cfg.output).write_text(json.dumps(result, indent=2))
    first, last = result["first_waypoint_l2"], result["last_history_waypoint_l2"]
    print("| read from the decoding state | validation L2 (m) |\n|---|---|")
    for name, value in first.items():
        print(f"| first waypoint: {name.replace('_', ' ')} | {value:.3f} |")
    for name, value in result["fresh_head_l2"].items():
        print(f"| first waypoint: new PointHead on these states, {name} | {value:.3f} |")
    for name, value in last.items():
        print(f"| last history waypoint: {name.replace('_', ' ')} | {value:.3f} |")


if __name__ == "__main__":
    main()
