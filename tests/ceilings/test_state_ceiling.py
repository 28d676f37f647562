"""`autotraces-ceiling`: an MLP fitted on history and goal alone, evaluated like any method."""

import json

import draccus
import numpy as np
import pytest
import torch
import yaml

from lerobot_autotraces.ceilings.ceiling_fit import (
    CeilingFitConfig,
    fit_state_mlp,
    future_pairs,
    load_ceiling,
)
from lerobot_autotraces.ceilings.state_ceiling import main
from lerobot_autotraces.envs import SocialNavEnv
from lerobot_autotraces.eval.closed_loop_drivers import CeilingDriver, steer_towards
from lerobot_autotraces.eval.evaluate import main as eval_main
from lerobot_autotraces.eval.metrics import EvalError
from lerobot_autotraces.suites.benchmark import main as benchmark_main
from lerobot_autotraces.suites.benchmark import run_benchmark
from lerobot_autotraces.suites.configuration_suite import BenchmarkConfig
from lerobot_autotraces.world.configuration_world import SampleDataConfig
from lerobot_autotraces.world.sample_data import write_sample_dataset
from tests.fixtures import refusal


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


@pytest.mark.slow
def test_the_fit_learns_the_future_from_the_history_and_keeps_its_best_validation_point(splits):
    train = future_pairs(str(splits / "train"), "local/train", 5)[:2]
    val = future_pairs(str(splits / "val"), "local/val", 5)[:2]
    assert train[0].shape == (24 * (20 - 5 + 1), 2 * 8 + 2) and train[1].shape[1:] == (5, 2)
    model, curve = fit_state_mlp(train, val, CeilingFitConfig(steps=600, validate_every=100, hidden=64))
    mean_path = np.linalg.norm(val[1] - train[1].mean(0), axis=-1).mean()  # what ignoring the input scores
    best = min(point["val_L2"] for point in curve)
    assert best < 0.7 * mean_path, (best, mean_path)
    predicted = model(torch.from_numpy(val[0])).detach().numpy()
    assert np.linalg.norm(predicted - val[1], axis=-1).mean() == pytest.approx(best, rel=1e-5)  # best kept


@pytest.mark.slow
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
    assert metrics["policy"] == "state_ceiling" and set(metrics["horizons"]) == {"3", "5"}
    moved = metrics["sensitivity"]["horizons"]["5"]
    assert moved["camera"]["displacement"] == 0.0 and moved["history"]["displacement"] > 0.1
    fit = json.loads((out / "ceiling" / "ceiling.json").read_text())["fit"]
    assert fit["train_samples"] == 24 * (20 - 5 + 1) and len(fit["curve"]) == 3


@pytest.mark.slow
def test_the_saved_ceiling_is_the_evaluated_one_and_drives_closed_loop(splits, tmp_path, capsys):
    out = tmp_path / "ceiling"
    args = [f"--train.root={splits / 'train'}", f"--validation.root={splits / 'val'}"]
    main(
        [
            *args,
            f"--dataset.root={splits / 'test'}",
            f"--output_dir={out}",
            "--horizons=[5]",
            "--fit.steps=100",
        ]
    )
    saved = load_ceiling(out / "ceiling")
    assert (saved.name, saved.history_length, saved.privileged) == ("state_ceiling", 8, False)
    predictions = np.load(out / "predictions.npz")
    test_states, _, test_indices = future_pairs(str(splits / "test"), "local/test", 5)
    states = dict(zip(test_indices.tolist(), test_states, strict=True))
    full = predictions["valid"] >= 5  # samples with 5 real motions after them
    inputs = np.stack([states[int(i)] for i in predictions["index"][full]])
    with torch.no_grad():
        again = saved.model(torch.from_numpy(inputs)).numpy()
    np.testing.assert_allclose(again, predictions["pred_5"][full], atol=1e-5)  # the saved is the evaluated

    env = SocialNavEnv(family="corridor")
    observation = env.reset(seed=3)[0]
    batch = {"agent_pos": observation["agent_pos"][None]}
    action = CeilingDriver(out / "ceiling", 8).act(batch, [env])[0]
    with torch.no_grad():
        first = saved.model(torch.from_numpy(batch["agent_pos"]))[0, 0].numpy()
    np.testing.assert_allclose(action[:2], first, atol=1e-6)  # it drives to its first predicted waypoint
    steered = CeilingDriver(out / "ceiling", 8, steer_waypoint=3).act(batch, [env])[0]
    with torch.no_grad():
        waypoints = saved.model(torch.from_numpy(batch["agent_pos"])).numpy().astype(np.float64)
    np.testing.assert_allclose(steered[:2], steer_towards(waypoints, 3)[0], atol=1e-6)
    with pytest.raises(EvalError, match="steer_waypoint=6: .* predicts waypoints 1 to 5"):
        CeilingDriver(out / "ceiling", 8, steer_waypoint=6)

    closed = tmp_path / "closed"
    drive = [f"--policy.path={out / 'ceiling'}", "--closed_loop.task=corridor", "--closed_loop.episodes=2"]
    eval_main([*drive, "--closed_loop.episode_time_s=15", f"--output_dir={closed}"])
    metrics = json.loads((closed / "metrics.json").read_text())
    assert (metrics["method"], metrics["episodes"]) == ("state_ceiling", 2)
    with pytest.raises(
        EvalError, match="reads 8 past waypoints .* environment gives 4: fit it on recordings of 4"
    ):
        CeilingDriver(out / "ceiling", 4)


def test_a_missing_split_is_refused_in_one_line(splits, tmp_path, capsys):
    args = [f"--train.root={tmp_path / 'nothing'}", f"--validation.root={splits / 'val'}"]
    line = refusal(
        capsys, main, [*args, f"--dataset.root={splits / 'test'}", f"--output_dir={tmp_path / 'o'}"]
    )
    missing = tmp_path / "nothing"
    assert line == f"autotraces-ceiling: --train.root='{missing}' is no LeRobotDataset (no meta/info.json)."
    assert not (tmp_path / "o").exists()


def _ceiling_suite(splits, tmp_path, **changes) -> dict:
    data = {
        name: {"name": name, "root": str(splits / name), "repo_id": f"local/{name}"}
        for name in ("train", "val")
    }
    suite = {
        "name": "ceiling",
        "output_dir": str(tmp_path / "suite"),
        "train_dataset": data["train"],
        "validation_dataset": data["val"],
        "test_datasets": [{"name": "test", "root": str(splits / "test"), "repo_id": "local/test"}],
        "horizons": [5],
        "batch_size": 16,
        "methods": [
            {"name": "ceiling", "baseline": "state_ceiling"},
            {"name": "constant_velocity", "baseline": "constant_velocity"},
        ],
        "claims": [{"better": "ceiling", "worse": "constant_velocity", "metric": "L2"}],
    }
    return suite | changes


@pytest.mark.slow
def test_a_suite_fits_the_ceiling_on_its_train_split_and_reuses_the_evaluation(splits, tmp_path, caplog):
    path = tmp_path / "suite.yaml"
    closed_loop = {
        "tasks": ["corridor"],
        "episodes": 1,
        "episode_time_s": 8,
        "references": ["straight_to_goal"],
    }
    path.write_text(yaml.safe_dump(_ceiling_suite(splits, tmp_path, closed_loop=closed_loop)))
    with caplog.at_level("INFO"):
        results = run_benchmark(draccus.parse(BenchmarkConfig, args=[f"--config_path={path}"]))
    assert "ceiling: fitted on" in caplog.text
    assert [row["policy"] for row in results["test"]] == ["ceiling", "constant_velocity"]
    key = json.loads((tmp_path / "suite" / "eval" / "test" / "ceiling" / "evaluation_key.json").read_text())
    assert set(key["fitted_on"]) == {"train", "validation"}  # a refit on other data is not reused
    caplog.clear()
    with caplog.at_level("INFO"):
        run_benchmark(draccus.parse(BenchmarkConfig, args=[f"--config_path={path}"]))
    assert "fitted on" not in caplog.text  # the finished evaluation is reused, nothing fitted again
    driven = json.loads(
        (tmp_path / "suite" / "closed_loop" / "corridor" / "ceiling" / "metrics.json").read_text()
    )
    assert driven["episodes"] == 1 and driven["method"] == "ceiling"  # the fitted ceiling drives too


@pytest.mark.parametrize(
    ("changes", "named"),
    [
        (
            {"validation_dataset": None},
            "baseline state_ceiling is fitted on train_dataset and validation_dataset",
        ),
        ({"methods": [{"name": "m", "baseline": "oracle"}]}, "unknown baseline 'oracle'"),
    ],
    ids=["no-validation-split", "unknown-baseline"],
)
def test_a_suite_the_ceiling_cannot_be_fitted_in_is_refused_before_anything_runs(
    splits, tmp_path, capsys, changes, named
):
    suite = _ceiling_suite(splits, tmp_path, claims=[], **changes)
    path = tmp_path / "suite.yaml"
    path.write_text(yaml.safe_dump(suite))
    line = refusal(capsys, benchmark_main, [f"--config_path={path}"])
    assert named in line, line
    assert not (tmp_path / "suite").exists()
