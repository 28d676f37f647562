"""What the non-visual inputs allow: a small MLP fitted on the train split's history and goal alone.

Every learned method reads the same `observation.state` (past waypoints and goal) beside its camera. A
network that reads only that state, fitted on the same recordings, bounds what history and goal can
predict; a learned method below it ignores even the inputs that need no vision, and one above it has
learned something from the camera. The fit keeps the weights of its best validation point (L2 at the
longest horizon), never of a test set.
"""

from __future__ import annotations

import json
import logging
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from torch import nn

from ..cli import command
from ..dataset_contract import ACTION_KEY, STATE_KEY
from ..geometry import compose_actions
from ..setting_ranges import Range, check_fields
from .dataset_checks import read_columns
from .evaluate import BAD_INPUT, DatasetRef, EvalConfig, check_options, evaluate, log_open_loop, write_atomic
from .metrics import EvalError
from .predictors import HorizonPrediction, Predictor

logger = logging.getLogger(__name__)

# The suite baseline name (`baseline: state_ceiling`) and the default method name.
CEILING = "state_ceiling"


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


def future_pairs(root: str, repo_id: str, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """(states (N, W), futures (N, horizon, 2)) of every frame with `horizon` real motions after it in its
    episode: the waypoints its next actions compose into, as the evaluation scores them."""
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
    return columns[STATE_KEY][rows].astype(np.float32), futures.astype(np.float32)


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
        self.register_buffer("state_std", torch.from_numpy(states.std(0) + 1e-3))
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


class StateCeilingPredictor(Predictor):
    """The fitted MLP as an evaluated method: reads `observation.state`, nothing else."""

    def __init__(self, model: StateMLP, history_length: int, name: str = CEILING):
        self.model, self.name = model, name
        self.history_length = history_length
        self.state_width = 2 * history_length + 2

    def predict(self, batch: dict, horizons: list[int]) -> dict[int, HorizonPrediction]:
        if max(horizons) > self.model.horizon:
            raise EvalError(f"the ceiling was fitted up to T = {self.model.horizon}, not {max(horizons)}.")
        state = batch[STATE_KEY].float()
        state = state[:, -1] if state.dim() == 3 else state
        with torch.no_grad():
            longest = self.model(state).numpy()
        size = state.shape[0]
        return {
            h: HorizonPrediction(longest[:, :h], np.ones(size, dtype=bool), np.zeros(size, dtype=int))
            for h in horizons
        }


def fit_ceiling(
    train: DatasetRef, validation: DatasetRef, horizon: int, cfg: CeilingFitConfig, name: str = CEILING
) -> tuple[StateCeilingPredictor, dict]:
    """The fitted predictor and what its fit saw (samples, settings, validation curve)."""
    train_pairs = future_pairs(train.root, train.repo_id, horizon)
    val_pairs = future_pairs(validation.root, validation.repo_id, horizon)
    width = train_pairs[0].shape[1]
    if width % 2 or val_pairs[0].shape[1] != width:
        raise EvalError(f"{train.root} and {validation.root} hold states of other widths.")
    model, curve = fit_state_mlp(train_pairs, val_pairs, cfg)
    fit = {
        "train_samples": len(train_pairs[0]),
        "validation_samples": len(val_pairs[0]),
        "fit": asdict(cfg),
        "curve": curve,
    }
    return StateCeilingPredictor(model, (width - 2) // 2, name), fit


@dataclass
class CeilingConfig:
    # Recordings the MLP is fitted on (the train split the learned methods were trained on).
    train: DatasetRef = field(default_factory=DatasetRef)
    # Recordings whose best point is kept (the validation split).
    validation: DatasetRef = field(default_factory=DatasetRef)
    # Recordings it is evaluated on, as `autotraces-eval` evaluates a checkpoint.
    dataset: DatasetRef = field(default_factory=DatasetRef)
    # Folder for metrics, tables, predictions and plots (as autotraces-eval writes them) and fit.json.
    output_dir: str = "outputs/ceiling"
    # Horizons T to evaluate (the MLP is fitted up to the longest).
    horizons: list[int] = field(default_factory=lambda: [5, 8, 10])
    # Evaluate at most this many samples, spread evenly (the same as a compared evaluation's).
    max_samples: int | None = None
    # Name shown in tables and plots.
    name: str = CEILING
    # Another autotraces-eval output folder of the same samples: paired differences against that method.
    compare_to: str | None = None
    # Samples re-predicted with the camera, history and goal withheld (the camera never moves it).
    sensitivity_samples: int = 32
    # How the MLP is fitted.
    fit: CeilingFitConfig = field(default_factory=CeilingFitConfig)


def _eval_config(cfg: CeilingConfig) -> EvalConfig:
    return EvalConfig(
        dataset=cfg.dataset,
        output_dir=cfg.output_dir,
        horizons=list(cfg.horizons),
        max_samples=cfg.max_samples,
        name=cfg.name,
        compare_to=cfg.compare_to,
        sensitivity_samples=cfg.sensitivity_samples,
    )


@command("autotraces-ceiling", bad_input=BAD_INPUT)
def main(cfg: CeilingConfig) -> None:
    """Fit the history-and-goal MLP on `train`, keep its best `validation` point, evaluate it on `dataset`."""
    for option, ref in (("train", cfg.train), ("validation", cfg.validation), ("dataset", cfg.dataset)):
        if not (Path(ref.root) / "meta" / "info.json").is_file():
            raise EvalError(f"--{option}.root={ref.root!r} is no LeRobotDataset (no meta/info.json).")
    check_options(eval_cfg := _eval_config(cfg))
    predictor, fit = fit_ceiling(cfg.train, cfg.validation, max(cfg.horizons), cfg.fit, cfg.name)
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / "fit.json", json.dumps(fit, indent=2))
    log_open_loop(evaluate(eval_cfg, predictor=predictor))


if __name__ == "__main__":
    main()
