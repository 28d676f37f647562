"""What the non-visual inputs allow: a small MLP fitted on the train split's history and goal alone.

Every learned method reads the same `observation.state` (past waypoints and goal) beside its camera. A
network that reads only that state, fitted on the same recordings, bounds what history and goal can
predict; a learned method below it ignores even the inputs that need no vision, and one above it has
learned something from the camera. The fit keeps the weights of its best validation point (L2 at the
longest horizon), never of a test set.
"""

from __future__ import annotations

import logging
from dataclasses import asdict
from pathlib import Path

from ..cli import command
from ..eval.configuration_eval import DatasetRef, EvalConfig
from ..eval.evaluate import BAD_INPUT, check_options, evaluate, log_open_loop
from ..eval.metrics import EvalError
from ..eval.predictors import HorizonPrediction, Predictor
from .ceiling_fit import (
    CeilingFitConfig,
    SavedCeiling,
    StateMLP,
    ceiling_predictions,
    fit_state_mlp,
    future_pairs,
    save_ceiling,
)
from .configuration_ceiling import CeilingConfig
from .privileged_ceiling import (
    PRIVILEGED,
    PrivilegedCeilingPredictor,
    fit_privileged_ceiling,
    privileged_features,
)

logger = logging.getLogger(__name__)

# The suite baseline name (`baseline: state_ceiling`) and the default method name.
CEILING = "state_ceiling"
# Where autotraces-ceiling saves the fitted ceiling under its output_dir (closed loop drives it from there).
CEILING_FOLDER = "ceiling"


class StateCeilingPredictor(Predictor):
    """The fitted MLP as an evaluated method: reads `observation.state`, nothing else."""

    def __init__(self, model: StateMLP, history_length: int, name: str = CEILING):
        self.model, self.name = model, name
        self.history_length = history_length
        self.state_width = 2 * history_length + 2

    def predict(self, batch: dict, horizons: list[int]) -> dict[int, HorizonPrediction]:
        return ceiling_predictions(self.model, batch, horizons)


def fit_ceiling(
    train: DatasetRef, validation: DatasetRef, horizon: int, cfg: CeilingFitConfig, name: str = CEILING
) -> SavedCeiling:
    """The MLP fitted on `train`'s states, at its best `validation` point, and what its fit saw."""
    train_pairs = future_pairs(train.root, train.repo_id, horizon)[:2]
    val_pairs = future_pairs(validation.root, validation.repo_id, horizon)[:2]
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
    return SavedCeiling(model, (width - 2) // 2, False, name, fit)


def ceiling_predictor(ceiling: SavedCeiling, dataset: DatasetRef) -> Predictor:
    """The ceiling evaluated on `dataset` (the privileged one looks up the perception of its frames)."""
    if ceiling.privileged:
        features = privileged_features(dataset.root, dataset.repo_id)
        return PrivilegedCeilingPredictor(ceiling.model, ceiling.history_length, features, ceiling.name)
    return StateCeilingPredictor(ceiling.model, ceiling.history_length, ceiling.name)


def _name(cfg: CeilingConfig) -> str:
    return cfg.name or (PRIVILEGED if cfg.privileged else CEILING)


def _eval_config(cfg: CeilingConfig) -> EvalConfig:
    return EvalConfig(
        dataset=cfg.dataset,
        output_dir=cfg.output_dir,
        horizons=list(cfg.horizons),
        max_samples=cfg.max_samples,
        name=_name(cfg),
        compare_to=cfg.compare_to,
        sensitivity_samples=cfg.sensitivity_samples,
    )


@command("autotraces-ceiling", bad_input=BAD_INPUT)
def main(cfg: CeilingConfig) -> None:
    """Fit the MLP on `train`, keep its best `validation` point, evaluate it on `dataset`."""
    for option, ref in (("train", cfg.train), ("validation", cfg.validation), ("dataset", cfg.dataset)):
        if not (Path(ref.root) / "meta" / "info.json").is_file():
            raise EvalError(f"--{option}.root={ref.root!r} is no LeRobotDataset (no meta/info.json).")
    check_options(eval_cfg := _eval_config(cfg))
    fit = fit_privileged_ceiling if cfg.privileged else fit_ceiling
    ceiling = fit(cfg.train, cfg.validation, max(cfg.horizons), cfg.fit, _name(cfg))
    out = Path(cfg.output_dir)
    save_ceiling(out / CEILING_FOLDER, ceiling)
    log_open_loop(evaluate(eval_cfg, predictor=ceiling_predictor(ceiling, cfg.dataset)))


if __name__ == "__main__":
    main()
