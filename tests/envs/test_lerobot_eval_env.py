"""Stock lerobot-eval runs stock ACT and Diffusion checkpoints and AutoTraces in
`--env.type=autotraces_social_nav` (installed plugin, no extra flag), and refuses a policy whose inputs the
environment does not give, naming them."""

import json
import subprocess
from pathlib import Path

import pytest

from tests.fixtures import TINY_ACT_ARGS, run_cli, train_checkpoint

pytestmark = pytest.mark.slow  # two lerobot CLI runs: about a minute on two cores


def _train(dataset_root: Path, out: Path, *policy_args: str) -> Path:
    """Two steps of stock lerobot-train on the sample dataset; the last checkpoint's pretrained_model."""
    data = ["--dataset.repo_id=local/sample", f"--dataset.root={dataset_root}"]
    return train_checkpoint(out / "train", *policy_args, *data)


@pytest.fixture(scope="module")
def act_checkpoint(sample_dataset_root, tmp_path_factory) -> Path:
    return _train(
        sample_dataset_root,
        tmp_path_factory.mktemp("act"),
        *TINY_ACT_ARGS,
    )


def _eval(checkpoint: Path, out: Path, *args: str) -> subprocess.CompletedProcess:
    return run_cli(
        "lerobot-eval",
        f"--policy.path={checkpoint}",
        "--policy.device=cpu",
        "--env.type=autotraces_social_nav",
        "--env.task=office",
        "--env.episode_time_s=4",
        "--eval.n_episodes=2",
        "--eval.batch_size=2",
        "--seed=1000",
        f"--output_dir={out}",
        *args,
    )


def test_lerobot_eval_runs_act_in_the_environment(act_checkpoint, tmp_path):
    result = _eval(act_checkpoint, tmp_path / "eval")
    assert result.returncode == 0, result.stderr[-3000:]
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 2 and 0.0 <= info["overall"]["pc_success"] <= 100.0
    videos = [Path(p) for p in info["overall"]["video_paths"]]
    assert len(videos) == 2 and all(p.is_file() and p.stat().st_size > 0 for p in videos)


def test_lerobot_eval_names_the_inputs_the_environment_lacks(act_checkpoint, tmp_path):
    result = _eval(act_checkpoint, tmp_path / "eval", "--env.history_length=7")
    assert result.returncode != 0
    assert "observation.state: the policy expects (18,), the environment gives (16,)" in result.stderr


def test_lerobot_eval_runs_diffusion_in_the_environment(sample_dataset_root, tmp_path):
    """Stock Diffusion (a small UNet) keeps its own two-frame history in LeRobot's loop."""
    checkpoint = _train(
        sample_dataset_root,
        tmp_path,
        "--policy.type=diffusion",
        "--policy.pretrained_backbone_weights=null",
        "--policy.down_dims=[32,64]",
        "--policy.n_obs_steps=2",
        "--policy.horizon=8",
        "--policy.n_action_steps=4",
        "--policy.use_group_norm=true",
    )
    result = _eval(
        checkpoint, tmp_path / "eval", "--policy.noise_scheduler_type=DDIM", "--policy.num_inference_steps=5"
    )
    assert result.returncode == 0, result.stderr[-3000:]
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 2 and len(info["overall"]["video_paths"]) == 2


@pytest.fixture(scope="module")
def autotraces_checkpoint(sample_dataset_root, tmp_path_factory) -> Path:
    return _train(
        sample_dataset_root,
        tmp_path_factory.mktemp("autotraces"),
        "--policy.type=autotraces",
        "--policy.backbone=tiny",
        "--policy.video_frames=2",
        "--policy.max_horizon=8",
        "--policy.train_horizon_range=[2,4]",
        "--policy.inference_horizon=4",
    )


def test_lerobot_eval_runs_autotraces_live_in_the_environment(autotraces_checkpoint, tmp_path):
    """One observation per step through select_action: the policy keeps the frames of its video."""
    result = _eval(autotraces_checkpoint, tmp_path / "eval")
    assert result.returncode == 0, result.stderr[-3000:]
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 2
    assert len(info["overall"]["video_paths"]) == 2


def test_closed_loop_evaluation_of_a_checkpoint(autotraces_checkpoint, tmp_path):
    from lerobot_autotraces.eval.closed_loop import evaluate_closed_loop
    from lerobot_autotraces.eval.configuration_eval import ClosedLoopConfig, EvalConfig, PolicyRef

    cfg = EvalConfig(
        policy=PolicyRef(path=str(autotraces_checkpoint)),
        closed_loop=ClosedLoopConfig(episodes=2, batch_size=2, episode_time_s=3),
        output_dir=str(tmp_path / "closed"),
        bootstrap_resamples=200,
    )
    result = evaluate_closed_loop(cfg)
    assert result["method"] == "autotraces-point" and result["episodes"] == 2
    assert result["seeds"] == [1000, 1001]
    assert (tmp_path / "closed" / "rollouts.png").is_file()
