"""Fitting the ceilings: a small MLP from each frame's inputs to the waypoints its next motions compose into.

Shared by the state ceiling (history and goal) and the privileged-perception ceiling (those and what the
simulator knows of the frame); both keep the weights of their best validation point, never a test set's.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import nn

from ..dataset_contract import ACTION_KEY, STATE_KEY
from ..eval.dataset_checks import read_columns
from ..eval.metrics import EvalError
from ..eval.predictors import HorizonPrediction
from ..geometry import compose_actions
from ..utils.jsonl_log import write_atomic
from ..utils.setting_ranges import Range, check_fields

logger = logging.getLogger(__name__)

# What `save_ceiling` writes: the settings (written last) and the weights.
CEILING_CONFIG = "ceiling.json"
CEILING_WEIGHTS = "model.safetensors"
CEILING_TYPE = "autotraces_ceiling"
# Least standard deviation an input is scaled by (its units: metres, or a share of the range for perception).
STD_FLOOR = 0.05


@dataclass
class CeilingFitConfig:
    # Width of the MLP's two hidden layers.
    hidden: int = 256
    # Optimiser steps.
    steps: int = 3000
    # Samples per step.
    batch_size: int = 128
    # AdamW learning rate.
    learning_rate: float = 1e-3
    # AdamW weight decay.
    weight_decay: float = 1e-4
    # Steps between validation points (the best one's weights are kept).
    validate_every: int = 250
    # Seed of the initialisation and the batches.
    seed: int = 0

    def __post_init__(self) -> None:
        check_fields(self, CEILING_FIT_RANGES, prefix="--fit.", error=EvalError)


CEILING_FIT_RANGES: dict[str, Range] = {
    "hidden": Range(1, 8192, whole=True),
    "steps": Range(1, 1_000_000, whole=True),
    "batch_size": Range(1, 65536, whole=True),
    "learning_rate": Range(0.0, 1.0, low_open=True),
    "weight_decay": Range(0.0, 10.0),
    "validate_every": Range(1, 1_000_000, whole=True),
    "seed": Range(0, 2**63 - 1, whole=True),
}


def future_pairs(root: str, repo_id: str, horizon: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(states (N, W), futures (N, horizon, 2), dataset indices (N,)) of every frame with `horizon` real
    motions after it in its episode: the waypoints its next actions compose into, as the evaluation scores
    them."""
    columns = read_columns(LeRobotDataset(repo_id, root=root))
    episodes, actions = columns["episode_index"], columns[ACTION_KEY]
    rows = [
        r
        for r in range(len(episodes) - horizon + 1)
        if episodes[r] == episodes[r + horizon - 1]  # frames of one episode are contiguous rows
    ]
    if not rows:
        raise EvalError(f"{root} has no frame with {horizon} real motions after it to fit on.")
    windows = np.stack([actions[r : r + horizon] for r in rows])
    futures = compose_actions(torch.from_numpy(windows).float())[..., :2].numpy()
    states = columns[STATE_KEY][rows].astype(np.float32)
    return states, futures.astype(np.float32), columns["index"][rows]


class StateMLP(nn.Module):
    """Inputs (standardised) -> future waypoints (in metres, through the train split's scale)."""

    def __init__(self, width: int, horizon: int, hidden: int):
        super().__init__()
        self.width, self.horizon, self.hidden = width, horizon, hidden
        self.net = nn.Sequential(
            nn.Linear(width, hidden),
            nn.GELU(),
            nn.Linear(hidden, hidden),
            nn.GELU(),
            nn.Linear(hidden, horizon * 2),
        )
        self.register_buffer("state_mean", torch.zeros(width))
        self.register_buffer("state_std", torch.ones(width))
        self.register_buffer("future_scale", torch.tensor(1.0))

    def standardise_on(self, states: np.ndarray, futures: np.ndarray) -> None:
        """Scale inputs by the train split's mean and std, outputs by its mean absolute waypoint."""
        self.state_mean.copy_(torch.from_numpy(states.mean(0)))
        # Floored, so an input nearly constant on train (a flag never set) cannot blow up on other data.
        self.state_std.copy_(torch.from_numpy(np.maximum(states.std(0), STD_FLOOR)))
        self.future_scale.fill_(float(np.abs(futures).mean()) + 1e-3)

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        out = self.net((state - self.state_mean) / self.state_std)
        return out.reshape(*state.shape[:-1], self.horizon, 2) * self.future_scale


def ceiling_predictions(
    model: StateMLP, batch: dict, horizons: list[int], perception: np.ndarray | None = None
) -> dict[int, HorizonPrediction]:
    """The MLP's answer to an evaluation batch at each horizon: its `observation.state` (the last frame's,
    for a stacked one), followed by `perception` (B, P) for the privileged ceiling."""
    if max(horizons) > model.horizon:
        raise EvalError(f"the ceiling was fitted up to T = {model.horizon}, not {max(horizons)}.")
    state = batch[STATE_KEY].float()
    state = state[:, -1] if state.dim() == 3 else state
    inputs = state if perception is None else torch.cat([state, torch.from_numpy(perception)], 1)
    with torch.no_grad():
        longest = model(inputs).numpy()
    size = state.shape[0]
    return {
        h: HorizonPrediction(longest[:, :h], np.ones(size, dtype=bool), np.zeros(size, dtype=int))
        for h in horizons
    }


def _l2(model: StateMLP, states: np.ndarray, futures: np.ndarray) -> float:
    with torch.no_grad():
        predicted = model(torch.from_numpy(states))
    return float(torch.linalg.norm(predicted - torch.from_numpy(futures), dim=-1).mean())


def fit_state_mlp(
    train: tuple[np.ndarray, np.ndarray], val: tuple[np.ndarray, np.ndarray] | None, cfg: CeilingFitConfig
) -> tuple[StateMLP, list[dict]]:
    """Fit on `train`; keep the weights of the best `val` point (the last step's without `val`)."""
    states, futures = train
    torch.manual_seed(cfg.seed)
    model = StateMLP(states.shape[1], futures.shape[1], cfg.hidden)
    model.standardise_on(states, futures)
    optimiser = torch.optim.AdamW(model.parameters(), lr=cfg.learning_rate, weight_decay=cfg.weight_decay)
    generator = torch.Generator().manual_seed(cfg.seed)
    x, y = torch.from_numpy(states), torch.from_numpy(futures)
    curve, best, best_state = [], float("inf"), None
    for step in range(1, cfg.steps + 1):
        batch = torch.randint(len(x), (min(cfg.batch_size, len(x)),), generator=generator)
        loss = torch.linalg.norm(model(x[batch]) - y[batch], dim=-1).mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        if val is not None and (step % cfg.validate_every == 0 or step == cfg.steps):
            point = {"step": step, "train_L2": _l2(model, states, futures), "val_L2": _l2(model, *val)}
            curve.append(point)
            logger.info(
                "ceiling step %d: train L2 %.3f m, val L2 %.3f m", step, point["train_L2"], point["val_L2"]
            )
            if point["val_L2"] < best:
                best, best_state = point["val_L2"], {k: v.clone() for k, v in model.state_dict().items()}
    if best_state is not None:
        model.load_state_dict(best_state)
    return model.eval(), curve


@dataclass
class SavedCeiling:
    """A fitted ceiling as a folder holds it: what a closed-loop run drives and a suite evaluates."""

    model: StateMLP
    # Past waypoints in the state it reads (its width is 2 x this + 2, with the goal).
    history_length: int
    # Whether it also reads the simulator's perception (the privileged-perception ceiling).
    privileged: bool
    # Its method name in tables.
    name: str
    # What its fit saw (samples, settings, validation curve, the datasets).
    fit: dict


def save_ceiling(folder: Path, ceiling: SavedCeiling) -> None:
    """OUT/model.safetensors and, written last, OUT/ceiling.json (a folder without it holds no ceiling)."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / CEILING_CONFIG).unlink(missing_ok=True)
    partial = folder / f".{CEILING_WEIGHTS}.partial"
    save_file({k: v.contiguous() for k, v in ceiling.model.state_dict().items()}, str(partial))
    partial.replace(folder / CEILING_WEIGHTS)
    model = ceiling.model
    config = {
        "type": CEILING_TYPE,
        "name": ceiling.name,
        "width": model.width,
        "horizon": model.horizon,
        "hidden": model.hidden,
        "history_length": ceiling.history_length,
        "privileged": ceiling.privileged,
        "fit": ceiling.fit,
    }
    write_atomic(folder / CEILING_CONFIG, json.dumps(config, indent=2) + "\n")


def is_ceiling(folder: str | Path) -> bool:
    """Whether `folder` holds a ceiling `save_ceiling` wrote (not a policy checkpoint)."""
    return (Path(folder) / CEILING_CONFIG).is_file()


def load_ceiling(folder: str | Path) -> SavedCeiling:
    """The ceiling `save_ceiling` wrote to `folder`, refusing a folder that holds none or another kind."""
    folder = Path(folder)
    try:
        config = json.loads((folder / CEILING_CONFIG).read_text())
        if config.get("type") != CEILING_TYPE:
            raise EvalError(f"{folder / CEILING_CONFIG} is no {CEILING_TYPE} (type {config.get('type')!r}).")
        model = StateMLP(int(config["width"]), int(config["horizon"]), int(config["hidden"]))
        model.load_state_dict(load_file(str(folder / CEILING_WEIGHTS)))
    except (OSError, ValueError, KeyError, TypeError, RuntimeError, SafetensorError) as err:
        raise EvalError(
            f"{folder} holds no readable ceiling ({CEILING_CONFIG} + {CEILING_WEIGHTS}): {err}"
        ) from err
    return SavedCeiling(
        model.eval(),
        int(config["history_length"]),
        bool(config["privileged"]),
        str(config["name"]),
        config["fit"],
    )
