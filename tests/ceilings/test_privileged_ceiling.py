"""The privileged-perception ceiling: each frame's scene as the simulator knew it, from the world's bags."""

import json

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from conversion.convert import ConvertConfig, convert
from lerobot_autotraces.backbones.world_vision import visible_column_angles
from lerobot_autotraces.ceilings.ceiling_fit import CeilingFitConfig
from lerobot_autotraces.ceilings.privileged_ceiling import (
    episode_perception,
    fit_privileged_ceiling,
    frame_steps,
    privileged_features,
    replayed_episode,
)
from lerobot_autotraces.ceilings.privileged_perception import PERCEPTION_WIDTH, env_perception
from lerobot_autotraces.ceilings.state_ceiling import main
from lerobot_autotraces.dataset_contract import ACTION_KEY, IMAGE_SHAPE, step_actions
from lerobot_autotraces.envs import SocialNavEnv
from lerobot_autotraces.eval.configuration_eval import DatasetRef
from lerobot_autotraces.eval.evaluate import main as eval_main
from lerobot_autotraces.eval.metrics import EvalError
from lerobot_autotraces.world.configuration_world import WorldConfig
from lerobot_autotraces.world.export import MANIFEST, generate
from tests.fixtures import refusal

pytestmark = pytest.mark.slow  # builds and converts a world


@pytest.fixture(scope="module")
def world_splits(tmp_path_factory):
    """Four short SCAND-format drives of the world, converted into a train and a test split."""
    root = tmp_path_factory.mktemp("privileged")
    generate(
        WorldConfig(
            output_dir=root / "raw",
            episodes=4,
            families="corridor,street",
            seed=5,
            max_duration_s=15.0,
            image_size="320x180",
        )
    )
    convert(
        ConvertConfig(
            source="scand",
            raw_dir=root / "raw",
            output_dir=root / "data",
            use_videos=False,
            test_fraction=0.5,
            min_segment_frames=5,
        )
    )
    return root


def _ref(root, split: str) -> DatasetRef:
    return DatasetRef(root=str(root / "data" / split), repo_id=f"local/{split}")


def test_each_frame_is_mapped_to_the_simulation_step_it_was_recorded_at(world_splits):
    """The replayed robot moves from each frame's step to the next frame's as the frame's stored action."""
    ref = _ref(world_splits, "train")
    dataset = LeRobotDataset(ref.repo_id, root=ref.root)
    actions = dataset.hf_dataset.select_columns(["index", ACTION_KEY]).with_format("numpy")[:]
    steps = frame_steps(ref.root, ref.repo_id)
    assert sorted(steps) == sorted(int(i) for i in actions["index"])
    episodes = {path: replayed_episode(world_splits / "raw" / path.split("/")[-1])[0] for path in {
        where.path for where in steps.values()
    }}  # fmt: skip
    stride = round(20 / dataset.fps)
    for index, action in zip(actions["index"], actions[ACTION_KEY], strict=True):
        where = steps[int(index)]
        poses = episodes[where.path].robot[[where.step, where.step + stride]]
        np.testing.assert_allclose(step_actions(poses)[0], action, atol=2e-3)


def test_perception_sees_the_scene_of_each_frame(world_splits):
    ref = _ref(world_splits, "test")
    features = privileged_features(ref.root, ref.repo_id)
    matrix = np.stack(list(features.values()))
    assert matrix.shape[1] == PERCEPTION_WIDTH and np.isfinite(matrix).all()
    rays = matrix[:, :12]
    assert ((rays > 0) & (rays <= 1)).all()
    assert rays.std(0).min() > 0.01  # what is in view changes along the drive, in every column


def test_the_ceiling_fits_and_evaluates_through_autotraces_ceiling(world_splits, tmp_path):
    train, test = _ref(world_splits, "train"), _ref(world_splits, "test")
    ceiling = fit_privileged_ceiling(train, test, 5, CeilingFitConfig(steps=60, validate_every=20, hidden=32))
    assert ceiling.fit["train_samples"] > 0 and len(ceiling.fit["curve"]) == 3
    out = tmp_path / "eval"
    main(
        [
            f"--train.root={train.root}",
            f"--train.repo_id={train.repo_id}",
            f"--validation.root={test.root}",
            f"--validation.repo_id={test.repo_id}",
            f"--dataset.root={test.root}",
            f"--dataset.repo_id={test.repo_id}",
            f"--output_dir={out}",
            "--horizons=[3,5]",
            "--privileged=true",
            "--fit.steps=60",
            "--fit.validate_every=20",
            "--sensitivity_samples=0",
        ]
    )
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["policy"] == "privileged_ceiling"
    assert np.isfinite(metrics["horizons"]["5"]["L2"])
    saved = json.loads((out / "ceiling" / "ceiling.json").read_text())
    assert saved["privileged"] and saved["fit"]["perception_width"] == PERCEPTION_WIDTH

    closed = tmp_path / "closed"
    drive = [f"--policy.path={out / 'ceiling'}", "--closed_loop.task=street", "--closed_loop.episodes=1"]
    eval_main([*drive, "--closed_loop.episode_time_s=10", f"--output_dir={closed}"])
    assert json.loads((closed / "metrics.json").read_text())["method"] == "privileged_ceiling"


def test_the_environment_gives_the_perception_its_recordings_give(world_splits):
    """What the ceiling drives on is what it was fitted on: at an episode's start, the live environment's
    perception of a recorded scene equals the recording's simulated again."""
    manifest = json.loads((world_splits / "raw" / MANIFEST).read_text())
    for entry in manifest["files"]:
        episode, _ = replayed_episode(world_splits / "raw" / entry["file"])
        env = SocialNavEnv(family=entry["family"], robot=entry["robot"])
        env.reset(options={"scene": episode.scene})
        angles = visible_column_angles("scand", entry["robot"], IMAGE_SHAPE[1])
        np.testing.assert_allclose(env_perception(env), episode_perception(episode, 0, angles), atol=1e-6)


def test_a_world_that_no_longer_replays_is_refused(world_splits, tmp_path):
    raw = tmp_path / "raw"
    raw.mkdir()
    manifest = json.loads((world_splits / "raw" / MANIFEST).read_text())
    entry = manifest["files"][0]
    (raw / entry["file"]).symlink_to(world_splits / "raw" / entry["file"])
    entry["scene_seed"] += 1
    (raw / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(EvalError, match="Simulating .* again gives"):
        replayed_episode(raw / entry["file"])


def test_a_dataset_not_written_from_the_world_is_refused(sample_dataset_root, capsys, tmp_path):
    message = refusal(
        capsys,
        main,
        [
            f"--train.root={sample_dataset_root}",
            f"--validation.root={sample_dataset_root}",
            f"--dataset.root={sample_dataset_root}",
            f"--output_dir={tmp_path / 'out'}",
            "--privileged=true",
        ],
    )
    assert "episode_sources" in message or MANIFEST in message
    assert not (tmp_path / "out" / "metrics.json").exists()
