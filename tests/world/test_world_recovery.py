"""Recovery recordings: perturbed starts and pushes the planner corrects, still real motions only."""

import json
import math

import numpy as np
import pytest

from conversion.convert import ConvertConfig, convert
from conversion.gnm import GnmTrajectory
from lerobot_autotraces.world import SimulationSettings, WorldConfig, generate, simulate
from lerobot_autotraces.world.export import MANIFEST, main
from lerobot_autotraces.world.recovery import RecoverySettings
from lerobot_autotraces.world.scenes import episode_scene
from tests.fixtures import assert_actions_reach_next_poses, final_poses, raw_odometry, refusal

PUSHED = RecoverySettings(start_offset_m=1.0, start_yaw_deg=60.0, push_interval_s=4.0, push_turn_rate=0.8)


def _heading_error(episode) -> np.ndarray:
    """Angle between the heading and the direction to the first goal, per step."""
    goal = np.asarray(episode.scene.robot_goals[0])
    to_goal = np.arctan2(goal[1] - episode.robot[:, 1], goal[0] - episode.robot[:, 0])
    return np.abs(np.angle(np.exp(1j * (to_goal - episode.robot[:, 2]))))


@pytest.mark.slow
def test_pushed_recordings_leave_the_expert_s_states_and_come_back():
    scene = episode_scene(["corridor", "street"], 3, 0)
    plain = simulate(scene, SimulationSettings(max_duration_s=40.0))
    pushed = simulate(scene, SimulationSettings(max_duration_s=40.0, recovery=PUSHED))
    again = simulate(scene, SimulationSettings(max_duration_s=40.0, recovery=PUSHED))
    assert np.array_equal(pushed.robot, again.robot)  # deterministic for the scene
    assert not np.allclose(pushed.robot[0], plain.robot[0])  # another start
    assert np.array_equal(pushed.pedestrians[:50], plain.pedestrians[:50]) or pushed.pedestrians.shape[1] == 0
    turns = np.abs(pushed.commands[:, 1])
    assert turns.max() <= 1.0 + 1e-9  # within the robot's turn-rate limit
    # The robot turns off its course and the planner steers it back: large heading errors, then small.
    errors = _heading_error(pushed)
    assert errors.max() > math.radians(25)
    assert errors[-20:].mean() < errors.max()
    assert pushed.summary()["obstacle_contact_steps"] == 0


@pytest.mark.slow
def test_recovery_worlds_keep_the_contract(tmp_path):
    raw = tmp_path / "raw"
    generate(
        WorldConfig(
            output_dir=raw, format="gnm", episodes=2, families="corridor,street", seed=4,
            max_duration_s=14.0, recovery=PUSHED,
        )
    )  # fmt: skip
    manifest = json.loads((raw / MANIFEST).read_text())
    assert all(entry["recovery"]["push_interval_s"] == 4.0 for entry in manifest["files"])
    report = convert(
        ConvertConfig(
            source="gnm", raw_dir=raw, output_dir=tmp_path / "data", use_videos=False, test_fraction=0.5,
            min_segment_frames=5,
        )
    )  # fmt: skip
    files = [raw / entry["file"] for entry in manifest["files"]]
    odometry = raw_odometry({path.stem: GnmTrajectory(path, 4.0) for path in files})
    frames = sum(
        assert_actions_reach_next_poses(
            tmp_path / "data" / split, final_poses(tmp_path / "data" / split, odometry)
        )
        for split in ("train", "test")
    )
    assert frames == report["frames"] > 0


@pytest.mark.parametrize("bad", ["--recovery.start_offset_m=-1", "--recovery.push_duration_s=0"])
def test_bad_recovery_settings_are_refused_in_one_line(tmp_path, capsys, bad):
    assert "recovery." in refusal(capsys, main, [f"--output_dir={tmp_path / 'x'}", bad])
