"""Takeover recordings: a driver leads the robot somewhere, the world's planner drives on from exactly that
state, and the recording (real motions only) starts there and can be simulated again."""

import json
from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from conversion.convert import ConvertConfig, convert
from conversion.scand import ScandBag
from lerobot_autotraces.ceilings.privileged_ceiling import frame_steps, replayed_episode
from lerobot_autotraces.dataset_contract import to_frame
from lerobot_autotraces.envs import SocialNavEnv
from lerobot_autotraces.eval.closed_loop_drivers import ReferenceDriver, stack_observations
from lerobot_autotraces.world import SimulationSettings, make_scene, simulate
from lerobot_autotraces.world.configuration_world import TakeoverConfig
from lerobot_autotraces.world.export import MANIFEST
from lerobot_autotraces.world.pedestrians import Crowd
from lerobot_autotraces.world.scenes import episode_scene
from lerobot_autotraces.world.simulate import SimulationStart
from lerobot_autotraces.world.takeover_recordings import main, takeover_steps
from tests.fixtures import episode_sources, refusal

SHORT = SimulationSettings(max_duration_s=12.0)


def test_a_start_at_the_scene_s_own_start_gives_the_plain_episode():
    scene = make_scene("plaza", 4)
    crowd = Crowd(scene.pedestrians, SHORT.crowd, seed=scene.seed)
    start = SimulationStart(scene.robot_start, 0.0, 0.0, 0, crowd.state())
    plain, resumed = simulate(scene, SHORT), simulate(scene, SHORT, start)
    assert plain.pedestrians.shape[1] > 0  # people whose noise stream must be restored too
    np.testing.assert_array_equal(resumed.robot, plain.robot)
    np.testing.assert_array_equal(resumed.pedestrians, plain.pedestrians)
    np.testing.assert_array_equal(resumed.headings, plain.headings)


def test_a_takeover_goes_on_from_the_environment_s_state_and_its_json_gives_the_run_back():
    env = SocialNavEnv("plaza")
    env.reset(seed=3)
    for _ in range(3):  # somewhere the expert's recordings never go
        env.step(np.array([0.9, 0.4, 0.4]))
    start, truth = env.simulation_start(), env.world_truth()
    episode = simulate(truth.scene, SHORT, start)
    np.testing.assert_array_equal(episode.robot[0], truth.pose)
    np.testing.assert_array_equal(episode.pedestrians[0], truth.people)
    assert episode.commands[0] == pytest.approx((start.speed, start.turn))
    again = simulate(truth.scene, SHORT, SimulationStart.from_json(json.loads(json.dumps(start.to_json()))))
    np.testing.assert_array_equal(again.robot, episode.robot)
    np.testing.assert_array_equal(again.pedestrians, episode.pedestrians)
    finished = SimulationStart(start.pose, 0.0, 0.0, len(truth.scene.robot_goals), start.crowd)
    with pytest.raises(ValueError, match="no goal left"):
        simulate(truth.scene, SHORT, finished)


def test_takeovers_every_few_seconds_and_just_before_the_drive_ended(tmp_path):
    every = TakeoverConfig(output_dir=tmp_path, takeover_min_s=2, takeover_max_s=10, takeover_every_s=2)
    assert takeover_steps(every, planned=10, driven=10, ended=False, fps=1) == [2, 4, 6, 8, 10]
    # A drive that ended (contact or goal) after 7 steps: up to backoff_s (2 s) before, that moment too.
    assert takeover_steps(every, planned=10, driven=7, ended=True, fps=1) == [2, 4, 5]
    assert takeover_steps(every, planned=10, driven=6, ended=True, fps=1) == [2, 4]
    assert takeover_steps(every, planned=10, driven=1, ended=True, fps=1) == [0]
    assert takeover_steps(every, planned=20, driven=20, ended=False, fps=2) == [4, 8, 12, 16, 20]
    once = TakeoverConfig(output_dir=tmp_path, takeover_min_s=2, takeover_max_s=10)
    assert takeover_steps(once, planned=6, driven=6, ended=False, fps=1) == [6]
    assert takeover_steps(once, planned=6, driven=3, ended=True, fps=1) == [1]


@pytest.mark.slow
def test_many_takeovers_per_drive_each_a_recording_from_the_driver_s_state(tmp_path):
    out = tmp_path / "takeover"
    main(
        [
            f"--output_dir={out}",
            "--episodes=1",
            "--families=street",
            "--seed=20000",
            "--takeover_min_s=1",
            "--takeover_max_s=4",
            "--takeover_every_s=1",
            "--max_duration_s=11",
            "--image_size=320x180",
        ]
    )
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["takeover"]["takeover_every_s"] == 1
    entries = manifest["files"]
    assert [entry["takeover"]["part"] for entry in entries] == list(range(len(entries)))
    assert [entry["takeover"]["driven_s"] for entry in entries] == [1.0, 2.0, 3.0, 4.0][: len(entries)]
    assert len({entry["file"] for entry in entries}) == len(entries) >= 3
    scene = episode_scene(["street"], 20000, 0)
    env = SocialNavEnv(scene.family, robot=entries[0]["robot"])
    observation, _ = env.reset(options={"scene": scene})
    driver = ReferenceDriver("straight_to_goal", env.history_length)
    driven = 0
    for entry in entries:  # each recording opens at the driver's state after driven_s, and replays
        while driven < entry["takeover"]["driven_s"]:  # one step a second
            observation, *_ = env.step(driver.act(stack_observations([observation]), [env])[0])
            driven += 1
        np.testing.assert_array_equal(env.world_truth().pose, entry["takeover"]["start"]["pose"])
        episode, _ = replayed_episode(out / entry["file"])
        assert episode.duration_s == pytest.approx(11.0)
        # The bag: the driver's whole drive so far as history, then the expert's 11 s from there.
        lead = env.episode_log().robot[:-1]
        poses = ScandBag(out / entry["file"]).read_streams().poses
        np.testing.assert_allclose(poses, np.concatenate([lead, episode.robot]), atol=1e-9)
    report = convert(
        ConvertConfig(
            source="scand", raw_dir=out, output_dir=tmp_path / "data", use_videos=False, test_fraction=0.0
        )
    )
    assert report["files_converted"] == len(entries)


@pytest.mark.slow
def test_takeover_recordings_start_where_the_driver_went_and_convert(tmp_path, capsys):
    out = tmp_path / "takeover"
    args = [
        f"--output_dir={out}",
        "--episodes=2",
        "--families=corridor,street",
        "--seed=20000",
        "--takeover_min_s=2",
        "--takeover_max_s=4",
        "--max_duration_s=25",
        "--image_size=320x180",
    ]
    main(args)
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["takeover"]["driver"] == "straight_to_goal"
    leads = {}
    for index, entry in enumerate(manifest["files"]):
        takeover = entry["takeover"]
        assert takeover["driver"] == "straight_to_goal" and 0 <= takeover["driven_s"] <= 4
        # The handed-over state is where the driver itself leads the robot in that scene ...
        scene = episode_scene(["corridor", "street"], 20000, index)
        env = SocialNavEnv(scene.family, robot=entry["robot"])
        observation, _ = env.reset(options={"scene": scene})
        driver = ReferenceDriver("straight_to_goal", env.history_length)
        for _ in range(round(takeover["driven_s"])):
            observation, *_ = env.step(driver.act(stack_observations([observation]), [env])[0])
        np.testing.assert_array_equal(env.world_truth().pose, takeover["start"]["pose"])
        # ... the bag's odometry holds the driver's last seconds before the first image, then the expert's
        # drive, which a replay gives again (checked against the recorded outcome).
        lead = env.episode_log().robot[:-1]  # every world step before the takeover
        assert len(lead) == round(takeover["lead_in_s"] / 0.05) == round(20 * takeover["driven_s"])
        streams = ScandBag(out / entry["file"]).read_streams()
        episode, _ = replayed_episode(out / entry["file"])
        np.testing.assert_allclose(streams.poses, np.concatenate([lead, episode.robot]), atol=1e-9)
        assert streams.image_times[0] == pytest.approx(streams.pose_times[len(lead)])
        leads[Path(entry["file"]).stem] = lead, episode.robot[0]
    report = convert(
        ConvertConfig(
            source="scand", raw_dir=out, output_dir=tmp_path / "data", use_videos=False, test_fraction=0.0
        )
    )
    assert report["files_converted"] == 2
    train = tmp_path / "data" / "train"
    steps = frame_steps(str(train), "x/train")
    assert steps and min(step.step for step in steps.values()) == 0  # the dataset's frames map to the replay
    # Each recording's first frame carries the driver's real history (1 s apart), not a standstill.
    table = LeRobotDataset("x/train", root=train).hf_dataset.with_format("numpy")[:]
    for source in episode_sources(train):
        lead, start = leads[source["recording"]]
        row = np.flatnonzero(
            (table["episode_index"] == source["episode_index"]) & (table["frame_index"] == 0)
        )
        seconds = len(lead) // 20
        past = [lead[len(lead) - 20 * min(k, seconds)] if seconds else start for k in range(8, 0, -1)]
        expected = to_frame(np.array(past)[:, :2], start)
        np.testing.assert_allclose(table["observation.state"][row[0]][:16].reshape(8, 2), expected, atol=1e-4)

    main([f"--output_dir={tmp_path / 'two'}", *args[1:], "--workers=2"])  # each worker its own driver
    for entry in manifest["files"]:
        assert (tmp_path / "two" / entry["file"]).read_bytes() == (out / entry["file"]).read_bytes()
    assert json.loads((tmp_path / "two" / MANIFEST).read_text())["files"] == manifest["files"]
    assert "is after" in refusal(
        capsys, main, [f"--output_dir={tmp_path / 'm'}", "--takeover_min_s=5", "--takeover_max_s=1"]
    )
    assert "do not apply" in refusal(
        capsys, main, [f"--output_dir={tmp_path / 'r'}", "--recovery.start_yaw_deg=30"]
    )
    line = refusal(capsys, main, [f"--output_dir={tmp_path / 'd'}", f"--driver={tmp_path / 'nothing'}"])
    assert "--driver=" in line and "checkpoint" in line
    assert not (tmp_path / "d").exists()  # nothing was written for a driver that does not load
