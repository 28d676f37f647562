import json
from pathlib import Path

import numpy as np
import pytest
import torch

from lerobot_autotraces.eval.baselines import constant_velocity, goal_line
from lerobot_autotraces.eval.configuration_eval import DatasetRef, EvalConfig, PolicyRef
from lerobot_autotraces.eval.evaluate import evaluate
from lerobot_autotraces.eval.metrics import HorizonAccumulator
from lerobot_autotraces.eval.predictors import PolicyPredictor
from lerobot_autotraces.geometry import compose_actions
from tests.fixtures import TINY_ACT_ARGS, train_checkpoint

HORIZON_KEYS = {"L2", "L1", "FDE", "IEAcc", "TPR", "L2@S", "L1@S", "goal_in_targets", "n", "n_recordings"}
HORIZON_KEYS |= {f"{m}_ci" for m in ("L2", "L1", "FDE", "IEAcc", "L2@S", "L1@S")}


def test_metrics_on_a_hand_computed_case():
    truth = np.array([[[1.0, 0.0], [2.0, 0.0]], [[1.0, 0.0], [2.0, 0.0]]])
    predicted = np.array([[[1.0, 3.0], [2.0, 4.0]], [[1.0, 0.0], [2.0, 0.0]]])  # errors 3 and 4 m, then 0
    acc = HorizonAccumulator(2)
    acc.add(predicted, truth, np.array([False, True]), np.array([7, 5]))
    row = acc.summary()
    assert row["L2"] == pytest.approx((3.5 + 0.0) / 2)
    assert row["L1"] == pytest.approx((3.5 + 0.0) / 2)  # |dx| + |dy| = 0 + 3, 0 + 4
    assert row["FDE"] == pytest.approx(2.0)
    assert row["IEAcc"] == 0.5 and row["TPR"] == 6.0 and row["n"] == 2
    assert row["L2@S"] == 0.0 and row["L1@S"] == 0.0


def test_l1_differs_from_l2_on_diagonal_errors():
    acc = HorizonAccumulator(1)
    acc.add(np.array([[[1.0, 1.0]]]), np.zeros((1, 1, 2)), np.array([True]), np.array([0]))
    row = acc.summary()
    assert row["L2"] == pytest.approx(np.sqrt(2)) and row["L1"] == pytest.approx(2.0)


def test_chunks_compose_into_waypoints():
    chunk = torch.tensor([[[1.0, 0.0, np.pi / 2], [1.0, 0.0, 0.0], [1.0, 0.0, np.pi / 2]]])
    waypoints = compose_actions(chunk)[0, :, :2]
    assert torch.allclose(waypoints, torch.tensor([[1.0, 0.0], [1.0, 1.0], [1.0, 2.0]]), atol=1e-6)


def test_baselines():
    history = np.array([[[-2.0, 0.0], [-1.0, 0.0]]])
    assert np.allclose(constant_velocity(history, np.array([[5.0, 0.0]]), 3)[0], [[1, 0], [2, 0], [3, 0]])
    line = goal_line(history, np.array([[0.0, 2.5]]), 4)[0]
    assert np.allclose(line, [[0, 1], [0, 2], [0, 2.5], [0, 2.5]])


@pytest.mark.slow
def test_baseline_evaluation_writes_the_documented_outputs(sample_dataset_root, tmp_path):
    metrics = evaluate(
        EvalConfig(
            baseline="constant_velocity",
            dataset=DatasetRef(root=sample_dataset_root),
            output_dir=str(tmp_path),
        )
    )
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    assert on_disk["policy"] == "constant_velocity" and on_disk["dataset"] == sample_dataset_root
    assert set(on_disk["horizons"]) == {"5", "8", "10"}
    for row in on_disk["horizons"].values():
        assert set(row) == HORIZON_KEYS
        assert isinstance(row["L2"], float) and isinstance(row["n"], int) and row["n"] > 0
    assert set(on_disk["latency_ms"]) == {"p50", "p95"}
    assert set(on_disk["spread"]) == set(on_disk["sensitivity"]["horizons"]) == {"5", "8", "10"}
    assert metrics["horizons"]["10"]["n"] < metrics["horizons"]["5"]["n"]  # needs 10 real future steps
    report = (tmp_path / "metrics.md").read_text()
    assert "| constant_velocity |" in report and "## Prediction spread" in report
    assert "## Input sensitivity" in report
    assert (tmp_path / "metrics.csv").read_text().count("constant_velocity") == 3
    for plot in ("cases.png", "l2_vs_horizon.png"):
        assert (tmp_path / plot).stat().st_size > 10_000


@pytest.fixture(scope="module")
def trained(sample_dataset_root, tmp_path_factory):
    """Tiny checkpoints of each kind, trained two steps each through stock lerobot-train."""
    root = tmp_path_factory.mktemp("ckpt")
    data = [f"--dataset.root={sample_dataset_root}", "--dataset.repo_id=local/sample"]
    runs = {
        "point": ["--policy.type=autotraces", "--policy.backbone=tiny", "--policy.video_frames=2"],
        "text": [
            "--policy.type=autotraces",
            "--policy.backbone=tiny",
            "--policy.video_frames=2",
            "--policy.trajectory_mode=text",
            "--policy.max_new_tokens=24",
        ],
        "fixed": [
            "--policy.type=autotraces",
            "--policy.backbone=tiny",
            "--policy.video_frames=2",
            "--policy.trajectory_mode=fixed",
        ],
        "act": TINY_ACT_ARGS,
    }
    return {kind: str(train_checkpoint(root / kind, *args, *data)) for kind, args in runs.items()}


@pytest.mark.parametrize("kind", ["point", "text", "fixed", "act"])
@pytest.mark.slow
def test_evaluator_runs_each_checkpoint_kind(trained, sample_dataset_root, tmp_path, kind):
    metrics = evaluate(
        EvalConfig(
            policy=PolicyRef(path=trained[kind]),
            dataset=DatasetRef(root=sample_dataset_root),
            output_dir=str(tmp_path),
            max_samples=6,
            batch_size=3,
        )
    )
    for row in metrics["horizons"].values():
        assert row["n"] > 0 and np.isfinite(row["L2"])
    if kind == "act":  # handed T: a constant, not a result
        assert metrics["horizons"]["5"]["IEAcc"] == 1.0
    if kind == "fixed":  # its answers always hold max_horizon (20) points, never exactly 5
        assert metrics["horizons"]["5"]["IEAcc"] == 0.0
        assert metrics["horizons"]["5"]["TPR"] == 0.0 and not metrics["generates_tokens"]
    if kind == "point":
        assert metrics["generates_tokens"] and metrics["horizons"]["5"]["TPR"] > 0
    assert metrics["latency_ms"]["p95"] >= metrics["latency_ms"]["p50"] > 0
    # Every report says how far the predictions spread and move when an input is withheld.
    sensitivity = metrics["sensitivity"]
    assert sensitivity["samples"] == 6 and set(sensitivity["horizons"]) == set(metrics["horizons"])
    for h, row in sensitivity["horizons"].items():
        assert row["n"] == 6 and np.isfinite(row["L2"])
        for part in ("camera", "history", "goal"):
            assert row[part]["displacement"] >= 0 and np.isfinite(row[part]["L2"])
        spread = metrics["spread"][h]
        assert spread["pred_std"] >= 0 and spread["truth_std"] > 0
        assert spread["n"] == metrics["horizons"][h]["n"]
    report = (tmp_path / "metrics.md").read_text()
    assert f"| {metrics['policy']} | 5 | 6 |" in report and "camera: moved (m)" in report


@pytest.mark.parametrize("kind", ["point", "act"])
@pytest.mark.slow
def test_sensitivity_predicted_with_the_withheld_copies_in_one_batch_equals_one_call_each(
    trained, sample_dataset_root, tmp_path, kind
):
    """A greedy policy's sample does not depend on its batch-mates, so stacking a batch with its withheld
    copies (what the evaluation does, to decode once instead of four times) measures the same."""
    results = {}
    for stacked in (True, False):
        predictor = PolicyPredictor(trained[kind])
        assert predictor.batch_independent
        predictor.batch_independent = stacked
        cfg = EvalConfig(
            policy=PolicyRef(path=trained[kind]),
            dataset=DatasetRef(root=sample_dataset_root),
            output_dir=str(tmp_path / str(stacked)),
            max_samples=6,
            batch_size=8,
            bootstrap_resamples=0,
        )
        results[stacked] = evaluate(cfg, predictor=predictor)["sensitivity"]["horizons"]
    for h, row in results[True].items():
        for part in ("camera", "history", "goal"):
            assert row[part]["displacement"] == pytest.approx(
                results[False][h][part]["displacement"], abs=1e-4
            )
            assert row[part]["L2"] == pytest.approx(results[False][h][part]["L2"], abs=1e-4)


@pytest.mark.slow
def test_policy_output_outside_the_contract_is_refused(trained, tmp_path):
    from lerobot_autotraces.eval.predictors import PolicyPredictor

    config_path = Path(trained["act"]) / "config.json"
    bad = tmp_path / "bad"
    bad.mkdir()
    for f in Path(trained["act"]).iterdir():
        (bad / f.name).write_bytes(f.read_bytes())
    config = json.loads(config_path.read_text())
    config["output_features"]["action"]["shape"] = [7]
    (bad / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match=r"\(3,\)"):
        PolicyPredictor(bad)


@pytest.mark.slow
def test_policy_overrides_reach_the_loaded_policy_in_open_and_closed_loop(
    trained, sample_dataset_root, tmp_path
):
    from lerobot.envs.utils import env_to_policy_features

    from lerobot_autotraces.envs import AutoTracesSocialNavEnv
    from lerobot_autotraces.eval.closed_loop_drivers import PolicyDriver
    from lerobot_autotraces.eval.metrics import EvalError
    from lerobot_autotraces.eval.predictors import PolicyPredictor

    saved = (Path(trained["act"]) / "config.json").read_text()
    overrides = {"n_action_steps": 3}
    assert PolicyPredictor(trained["act"], overrides=overrides).policy.config.n_action_steps == 3
    features = env_to_policy_features(AutoTracesSocialNavEnv(task="office"))
    driver = PolicyDriver(trained["act"], "cpu", False, features, overrides=overrides)
    assert driver.policy.config.n_action_steps == 3
    replanning = PolicyDriver(trained["act"], "cpu", False, features, n_action_steps=2, overrides=overrides)
    assert replanning.policy.config.n_action_steps == 2  # the closed loop's own re-planning setting wins
    metrics = evaluate(
        EvalConfig(
            policy=PolicyRef(path=trained["act"]),
            dataset=DatasetRef(root=sample_dataset_root),
            output_dir=str(tmp_path / "eval"),
            horizons=[5],
            max_samples=3,
            batch_size=3,
            policy_overrides=overrides,
        )
    )
    assert metrics["policy_overrides"] == overrides
    assert (Path(trained["act"]) / "config.json").read_text() == saved  # the checkpoint is untouched
    with pytest.raises(EvalError, match="act policy config has no field 'num_inference_steps'"):
        PolicyPredictor(trained["act"], overrides={"num_inference_steps": 10})


@pytest.mark.slow
def test_a_checkpoint_steers_one_step_towards_a_later_waypoint_of_its_own_plan(trained):
    from lerobot.envs.utils import env_to_policy_features

    from lerobot_autotraces.envs import AutoTracesSocialNavEnv, SocialNavEnv
    from lerobot_autotraces.eval.closed_loop_drivers import PolicyDriver, stack_observations, steer_towards
    from lerobot_autotraces.eval.metrics import EvalError

    env_cfg = AutoTracesSocialNavEnv(task="office")
    features = env_to_policy_features(env_cfg)
    env = SocialNavEnv(**env_cfg.gym_kwargs)
    observation, _ = env.reset(seed=0)
    batch = stack_observations([observation])
    driver = PolicyDriver(trained["point"], "cpu", False, features, steer_waypoint=3)
    driver.reset()
    motion = driver.act(batch, [env])[0]
    # The chunk's motions, composed again, are the predicted waypoints: the step is along the arc through
    # the third of them, as long as the first.
    waypoints = driver.policy.last_prediction.waypoints.double().cpu().numpy()
    np.testing.assert_allclose(motion[:2], steer_towards(waypoints, 3)[0], atol=1e-4)
    act = PolicyDriver(trained["act"], "cpu", False, features, steer_waypoint=2)
    act.reset()
    assert np.isfinite(act.act(batch, [env])).all()
    with pytest.raises(EvalError, match="re-plans at every step"):
        PolicyDriver(trained["point"], "cpu", False, features, n_action_steps=2, steer_waypoint=2)
    with pytest.raises(EvalError, match="steer_waypoint=11: .* predicts waypoints 1 to 10"):
        PolicyDriver(trained["point"], "cpu", False, features, steer_waypoint=11)


@pytest.mark.slow
def test_an_evaluation_time_inference_horizon_reaches_the_saved_prompt_step(trained, sample_dataset_root):
    """The saved preprocessor keeps the trained `inference_horizon`; an override must reach its prompts."""
    from lerobot.envs.utils import env_to_policy_features

    from lerobot_autotraces.envs import AutoTracesSocialNavEnv, SocialNavEnv
    from lerobot_autotraces.eval.closed_loop_drivers import PolicyDriver, stack_observations
    from lerobot_autotraces.eval.predictors import PolicyPredictor

    overrides = {"inference_horizon": 3}
    predictor = PolicyPredictor(trained["point"], overrides=overrides)
    assert predictor.policy.config.inference_horizon == 3
    env_cfg = AutoTracesSocialNavEnv(task="office")
    driver = PolicyDriver(
        trained["point"], "cpu", False, env_to_policy_features(env_cfg), n_action_steps=2, overrides=overrides
    )
    env = SocialNavEnv(**env_cfg.gym_kwargs)
    observation, _ = env.reset(seed=0)
    driver.reset()
    # The policy refuses prompts its config did not ask for.
    motion = driver.act(stack_observations([observation]), [env])
    assert motion.shape == (1, 3)
    assert driver.policy.last_prediction.horizons.tolist() == [3]
