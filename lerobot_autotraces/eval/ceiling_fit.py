"""Fitting the ceilings: a small MLP from each frame's inputs to the waypoints its next motions compose into.

Shared by the state ceiling (history and goal) and the privileged-perception ceiling (those and what the
simulator knows of the frame); both keep the weights of their best validation point, never a test set's.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from torch import nn

from ..dataset_contract import ACTION_KEY, STATE_KEY
from ..geometry import compose_actions
from ..setting_ranges import Range, check_fields
from .dataset_checks import read_columns
from .metrics import EvalError

logger = logging.getLogger(__name__)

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
    """State (standardised) -> future waypoints (in metres, through the train split's scale)."""

    def __init__(self, width: int, horizon: int, hidden: int, states: np.ndarray, futures: np.ndarray):
        super().__init__()
        self.horizon = horizon
        self.net = nn.Sequential(
            nn.Linear(width, hidden),
            nn.GELU(),
            nn.Linear(hidden, hidden),
            nn.GELU(),
            nn.Linear(hidden, horizon * 2),
        )
        self.register_buffer("state_mean", torch.from_numpy(states.mean(0)))
        # Floored, so an input nearly constant on train (a flag never set) cannot blow up on other data.
        self.register_buffer("state_std", torch.from_numpy(np.maximum(states.std(0), STD_FLOOR)))
        self.register_buffer("future_scale", torch.tensor(float(np.abs(futures).mean()) + 1e-3))

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        out = self.net((state - self.state_mean) / self.state_std)
        return out.reshape(*state.shape[:-1], self.horizon, 2) * self.future_scale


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
    model = StateMLP(states.shape[1], futures.shape[1], cfg.hidden, states, futures)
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
