"""`autotraces-ceiling`: an MLP fitted on history and goal alone, evaluated like any method."""

import json

import numpy as np
import pytest
import torch

from lerobot_autotraces.eval.state_ceiling import CeilingFitConfig, fit_state_mlp, future_pairs, main
from lerobot_autotraces.sample_data import SampleDataConfig, write_sample_dataset

from .refusals import refusal


@pytest.fixture(scope="module")
def splits(tmp_path_factory):
    """Three sample datasets of random arcs (which the history predicts): train, validation, test."""
    root = tmp_path_factory.mktemp("ceiling")
    for name, seed, episodes in (("train", 0, 24), ("val", 1, 4), ("test", 2, 4)):
        cfg = SampleDataConfig(
            output_dir=root / name, episodes=episodes, frames=20, seed=seed, use_videos=False
        )
        write_sample_dataset(cfg)
    return root


def test_the_fit_learns_the_future_from_the_history_and_keeps_its_best_validation_point(splits):
    train = future_pairs(str(splits / "train"), "local/train", 5)
    val = future_pairs(str(splits / "val"), "local/val", 5)
    assert train[0].shape == (24 * (20 - 5 + 1), 2 * 8 + 2) and train[1].shape[1:] == (5, 2)
    model, curve = fit_state_mlp(train, val, CeilingFitConfig(steps=600, validate_every=100, hidden=64))
    mean_path = np.linalg.norm(val[1] - train[1].mean(0), axis=-1).mean()  # what ignoring the input scores
    best = min(point["val_L2"] for point in curve)
    assert best < 0.7 * mean_path, (best, mean_path)
    predicted = model(torch.from_numpy(val[0])).detach().numpy()
    assert np.linalg.norm(predicted - val[1], axis=-1).mean() == pytest.approx(best, rel=1e-5)  # best kept


def test_the_ceiling_is_evaluated_like_a_method_and_never_moves_with_the_camera(splits, tmp_path):
    out = tmp_path / "ceiling"
    main(
        [
            f"--train.root={splits / 'train'}",
            f"--validation.root={splits / 'val'}",
            f"--dataset.root={splits / 'test'}",
            f"--output_dir={out}",
            "--horizons=[3,5]",
            "--fit.steps=300",
            "--fit.validate_every=100",
            "--sensitivity_samples=8",
        ]
    )
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["policy"] == "ceiling_history_goal" and set(metrics["horizons"]) == {"3", "5"}
    moved = metrics["sensitivity"]["horizons"]["5"]
    assert moved["camera"]["displacement"] == 0.0 and moved["history"]["displacement"] > 0.1
    fit = json.loads((out / "fit.json").read_text())
    assert fit["train_samples"] == 24 * (20 - 5 + 1) and len(fit["curve"]) == 3


def test_a_missing_split_is_refused_in_one_line(splits, tmp_path, capsys):
    args = [f"--train.root={tmp_path / 'nothing'}", f"--validation.root={splits / 'val'}"]
    line = refusal(
        capsys, main, [*args, f"--dataset.root={splits / 'test'}", f"--output_dir={tmp_path / 'o'}"]
    )
    missing = tmp_path / "nothing"
    assert line == f"autotraces-ceiling: --train.root='{missing}' is no LeRobotDataset (no meta/info.json)."
    assert not (tmp_path / "o").exists()
