"""Converters: contract numerics on analytic paths, episode ends, cuts, splits, faults, atomic output, real
formats, ACT."""

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch
from lerobot.datasets import LeRobotDataset

from conversion.convert import ConvertConfig, convert, main
from conversion.errors import ConversionError
from conversion.gnm import GnmTrajectory
from conversion.merge import EPISODE_SOURCES
from conversion.recon import ReconFile
from conversion.recording import Recording, RecordingError, Streams
from conversion.resample import SamplingSettings, sample
from conversion.scand import ScandBag
from conversion.splits import assign_splits, read_split_file, split_counts
from lerobot_autotraces.dataset_contract import (
    NAVIGATION_METADATA,
    crop_and_resize,
    read_navigation_metadata,
    robot_frame_states,
    segment_frames,
    step_actions,
    wrap_angle,
)
from lerobot_autotraces.geometry import compose_actions
from lerobot_autotraces.world.raw_writers import write_gnm_folder, write_recon_hdf5, write_scand_bag
from tests.fixtures import (
    assert_actions_reach_next_poses,
    episode_sources,
    final_poses,
    raw_odometry,
    refusal,
)

BIN = Path(sys.executable).parent
SAMPLING = SamplingSettings(fps=1, pair_tolerance_s=0.1, max_speed_mps=5.0)


def circle(t: np.ndarray) -> np.ndarray:
    """Counter-clockwise circle of radius 4 m at 0.8 m/s from the origin, heading +x."""
    t = np.asarray(t, dtype=np.float64)
    return np.stack([4 * np.sin(0.2 * t), 4 * (1 - np.cos(0.2 * t)), 0.2 * t], axis=-1)


def line(t: np.ndarray) -> np.ndarray:
    """Straight line at 1.2 m/s from (3, -2), heading 0.7 rad."""
    t = np.asarray(t, dtype=np.float64)
    return np.stack([3 + 1.2 * t * np.cos(0.7), -2 + 1.2 * t * np.sin(0.7), np.full_like(t, 0.7)], axis=-1)


PATHS = {"circle": circle, "line": line}


@dataclass
class Synthetic(Recording):
    """Camera at 10 Hz from t = 0, odometry at 50 Hz (offset by 3 ms), along an analytic path; yaw wrapped."""

    name: str
    path_name: str = "circle"
    duration_s: float = 30.0
    undecodable: tuple[int, ...] = ()  # image positions that do not decode
    error: str | None = None  # read_streams raises RecordingError(error)
    split_group: str = ""
    source: str = "gnm"
    robot: str = "synthetic"

    def __post_init__(self) -> None:
        self.split_group = self.split_group or self.name

    def read_streams(self) -> Streams:
        if self.error:
            raise RecordingError(self.error)
        pose_times = np.arange(-0.017, self.duration_s + 0.05, 0.02)
        poses = PATHS[self.path_name](pose_times)
        poses[:, 2] = wrap_angle(poses[:, 2])
        return Streams(image_times=np.arange(0.0, self.duration_s, 0.1), pose_times=pose_times, poses=poses)

    def load_images(self, indices: list[int]) -> list[np.ndarray | None]:
        return [None if i in self.undecodable else np.full((90, 160, 3), i % 256, np.uint8) for i in indices]


def in_frame(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Reference transform: rotate (p - p_t) by -yaw_t."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    d = points - pose[:2]
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def config(tmp_path: Path, **overrides) -> ConvertConfig:
    fields = {"source": "gnm", "raw_dir": tmp_path, "output_dir": tmp_path / "out", "use_videos": False}
    return ConvertConfig(**{**fields, **overrides})


def columns(root: Path) -> dict[str, np.ndarray]:
    dataset = LeRobotDataset("local/test", root=root)
    keys = ["observation.state", "action", "pose", "episode_index", "frame_index"]
    return dataset.hf_dataset.select_columns(keys).with_format("numpy")[:]


def assert_contract(root: Path, path_of, goal_steps: int = 30) -> None:
    """Every episode's pose, history, goal and composed actions match its analytic path within 1e-4 m;
    an episode of K poses (start_s .. end_s at 1 Hz) is K-1 frames, the final pose ending the last action."""
    data = columns(root)
    for episode in episode_sources(root):
        rows = np.flatnonzero(data["episode_index"] == episode["episode_index"])
        assert episode["frames"] == len(rows) and episode["end_s"] == pytest.approx(
            episode["start_s"] + len(rows)
        )
        truth = path_of(episode["recording"])(episode["start_s"] + np.arange(len(rows) + 1))
        states, actions = data["observation.state"][rows], data["action"][rows]
        np.testing.assert_allclose(data["pose"][rows][:, :2], truth[:-1, :2], atol=1e-4)
        final = len(rows)  # index of the final pose, which is no frame
        for t in range(len(rows)):
            past = [max(t - k, 0) for k in range(8, 0, -1)]
            expected = in_frame(truth[past + [min(t + goal_steps, final)], :2], truth[t])
            np.testing.assert_allclose(states[t].reshape(9, 2), expected, atol=1e-4)
            for k in (1, 3, 7):
                if t + k <= final:
                    composed = compose_actions(torch.from_numpy(actions[t : t + k]))[-1, :2].numpy()
                    np.testing.assert_allclose(composed, in_frame(truth[t + k, :2], truth[t]), atol=1e-4)


def test_contract_arrays_on_analytic_paths():
    for path in PATHS.values():
        poses = path(np.arange(25.0))
        states = robot_frame_states(poses, history_length=8, goal_steps=10)
        actions = step_actions(poses)
        assert actions.shape == (24, 3)  # the final pose ends the last motion: no invented action for it
        for t in range(25):
            past = [max(t - k, 0) for k in range(8, 0, -1)]
            expected = in_frame(poses[past + [min(t + 10, 24)], :2], poses[t])
            np.testing.assert_allclose(states[t].reshape(9, 2), expected, atol=1e-4)
            for k in range(1, min(6, 25 - t)):
                composed = compose_actions(torch.from_numpy(actions[t : t + k]))[-1, :2].numpy()
                np.testing.assert_allclose(composed, in_frame(poses[t + k, :2], poses[t]), atol=1e-4)


def test_a_segment_of_k_poses_is_k_minus_1_frames_of_real_motion():
    poses = circle(np.arange(12.0))
    states, actions, frame_poses = segment_frames(poses, history_length=8, goal_steps=30)
    assert len(states) == len(actions) == len(frame_poses) == 11
    np.testing.assert_allclose(frame_poses, poses[:-1], atol=1e-6)
    composed = compose_actions(torch.from_numpy(actions))[-1, :2].numpy()
    np.testing.assert_allclose(
        composed, in_frame(poses[-1, :2], poses[0]), atol=1e-4
    )  # ends at the final pose
    for t in range(11):  # a goal 30 s ahead clamps to the final pose, which no frame holds
        np.testing.assert_allclose(states[t, -2:], in_frame(poses[-1, :2], poses[t]), atol=1e-4)
    assert (np.linalg.norm(actions[:, :2], axis=1) > 0.7).all()


@dataclass
class DrivingBeforeTheCamera(Synthetic):
    """Odometry from 5.5 s before the first image: the robot was already driving when the camera started."""

    def read_streams(self) -> Streams:
        streams = super().read_streams()
        pose_times = np.arange(-5.5, self.duration_s + 0.05, 0.02)
        poses = PATHS[self.path_name](pose_times)
        poses[:, 2] = wrap_angle(poses[:, 2])
        return Streams(image_times=streams.image_times, pose_times=pose_times, poses=poses)


def test_odometry_before_the_first_image_is_the_first_frames_history(tmp_path):
    timeline = sample(DrivingBeforeTheCamera("early").read_streams(), SAMPLING)
    np.testing.assert_allclose(timeline.lead, circle(-np.arange(5.0, 0.0, -1.0)), atol=1e-6)  # -5 .. -1 s
    assert len(sample(Synthetic("plain").read_streams(), SAMPLING).lead) == 0  # it starts with the camera
    convert(config(tmp_path, test_fraction=0.0, val_fraction=0.0), [DrivingBeforeTheCamera("early")])
    first = columns(tmp_path / "out" / "train")["observation.state"][0].reshape(9, 2)
    past = circle(np.array([-5.0, -5.0, -5.0, -5.0, -4.0, -3.0, -2.0, -1.0]))  # clamps where odometry ends
    np.testing.assert_allclose(first[:8], in_frame(past[:, :2], circle(np.array(0.0))), atol=1e-4)


def test_crop_keeps_the_centre_at_4_to_3():
    image = np.zeros((90, 200, 3), np.uint8)
    image[:, 40:160] = 255  # exactly the central 120 x 90 (4:3) window
    out = crop_and_resize(image, 160, 120)
    assert out.shape == (120, 160, 3) and out.min() == 255


def _streams(poses_at, duration=30.0, image_times=None, pose_times=None) -> Streams:
    pose_times = np.arange(0.0, duration, 0.05) if pose_times is None else pose_times
    image_times = np.arange(0.0, duration, 0.1) if image_times is None else image_times
    return Streams(image_times=image_times, pose_times=pose_times, poses=poses_at(pose_times))


def _runs(timeline, min_frames=1):
    return [stop - start for start, stop in timeline.segments(min_frames)]


def test_a_stop_or_reversal_ends_a_segment():
    def stop_then_reverse(t):
        s = np.where(t < 10, t, np.where(t < 15, 10.0, np.where(t < 22, 10 + (t - 15), 17 - (t - 22))))
        return np.stack([s, np.zeros_like(s), np.zeros_like(s)], axis=-1)

    timeline = sample(_streams(stop_then_reverse), SAMPLING)
    assert _runs(timeline) == [11, 1, 1, 1, 1, 8] + [1] * 7  # stopped 10..15 s, reversing from 22 s
    assert timeline.cuts["stop_or_reverse"] == 12 and not timeline.faults


def test_faults_are_named_and_split_the_segment():
    times = np.arange(0.0, 30.0, 0.05)
    poses = line(times)
    poses[times >= 14.02, 0] += 20.0  # odometry jumps 20 m
    poses[5] = np.nan
    times = np.concatenate([times, times[:3]])  # duplicated stamps, out of order
    poses = np.concatenate([poses, poses[:3]])
    streams = Streams(image_times=np.arange(0.0, 30.0, 0.1), pose_times=times, poses=poses)
    timeline = sample(streams, SAMPLING)
    assert _runs(timeline) == [15, 15]
    faults = " | ".join(timeline.faults)
    assert "1 messages with NaN" in faults and "3 messages with a duplicate timestamp" in faults
    assert "out of order" in faults and "odometry jumps 20.0" in faults and "t=14.00 s" in faults


def test_yaw_is_interpolated_along_the_shorter_arc():
    pose_times = np.arange(0.0, 6.0)
    poses = np.column_stack([pose_times, np.zeros(6), wrap_angle(3.0 + 0.2 * pose_times)])  # wraps at 0.7 s
    streams = Streams(image_times=pose_times[:-1] + 0.5, pose_times=pose_times, poses=poses)
    timeline = sample(streams, SamplingSettings(fps=1, pair_tolerance_s=0.51, max_speed_mps=5.0))
    np.testing.assert_allclose(np.unwrap(timeline.poses[:, 2]), 3.1 + 0.2 * np.arange(5), atol=1e-9)
    np.testing.assert_allclose(timeline.poses[:, 0], pose_times[:-1] + 0.5)


def test_missing_images_and_undecodable_frames_split_the_segment():
    image_times = np.concatenate([np.arange(0.0, 9.55, 0.1), np.arange(13.0, 30.0, 0.1)])  # no frame 10..12
    timeline = sample(_streams(line, image_times=image_times), SAMPLING)
    assert _runs(timeline) == [10, 17] and timeline.cuts["missing_data"] == 3
    timeline.drop_undecodable([20])
    assert _runs(timeline) == [10, 7, 9] and "does not decode" in timeline.faults[0]
    assert _runs(timeline, min_frames=8) == [10, 9]


@dataclass
class Named(Recording):
    name: str
    split_group: str
    source: str = "scand"
    robot: str = "spot"

    def read_streams(self) -> Streams:
        raise NotImplementedError

    def load_images(self, indices):
        raise NotImplementedError


def test_splits_by_group_deterministic_and_from_split_files(tmp_path):
    names = [f"no{i}vc_{i}_0" for i in range(10)] + [f"no{i}vcF_{i}_0" for i in range(10)]
    trajs = [GnmTrajectory(tmp_path / n, 4.0, source="gostanford", all_names=frozenset(names)) for n in names]
    splits = assign_splits(trajs, test_fraction=0.3, seed=3)
    assert splits == assign_splits(trajs, test_fraction=0.3, seed=3)
    assert splits != assign_splits(trajs, test_fraction=0.3, seed=4)
    assert splits[:10] == splits[10:] and splits.count("test") == 6  # 3 of 10 twin groups

    (tmp_path / "traj_names.txt").write_text("no2vc_2_0\nno5vcF_5_0\n")
    splits = assign_splits(trajs, 0.1, 0, read_split_file(tmp_path / "traj_names.txt"))
    assert {trajs[i].name for i, s in enumerate(splits) if s == "test"} == {
        "no2vc_2_0",
        "no2vcF_2_0",
        "no5vc_5_0",
        "no5vcF_5_0",
    }

    bags = [Named(n, n) for n in ("A_Spot_x", "B_Spot_y", "C_Jackal_z")]
    for split, listed in {"train": "A_Spot_x_0\nA_Spot_x_1\n", "test": "B_Spot_y_3\n"}.items():
        (tmp_path / "gnm_splits" / split).mkdir(parents=True)
        (tmp_path / "gnm_splits" / split / "traj_names.txt").write_text(listed)
    split_file = read_split_file(tmp_path / "gnm_splits")
    assert assign_splits(bags, 0.1, 0, split_file, segment_names=True) == ["train", "test", None]


def test_val_is_drawn_by_group_beside_test_and_never_empties_train(tmp_path):
    names = [f"no{i}vc_{i}_0" for i in range(10)] + [f"no{i}vcF_{i}_0" for i in range(10)]
    trajs = [GnmTrajectory(tmp_path / n, 4.0, source="gostanford", all_names=frozenset(names)) for n in names]
    splits = assign_splits(trajs, 0.3, 3, val_fraction=0.2)
    assert splits == assign_splits(trajs, 0.3, 3, val_fraction=0.2)
    assert splits != assign_splits(trajs, 0.3, 4, val_fraction=0.2)
    assert splits[:10] == splits[10:]  # twins together
    assert (splits.count("train"), splits.count("val"), splits.count("test")) == (10, 4, 6)  # 5, 2, 3 groups
    without_val = assign_splits(trajs, 0.3, 3)
    assert [s == "test" for s in splits] == [s == "test" for s in without_val]  # the same test split
    # Few groups: at least one of a split with a positive fraction, but train keeps one (test goes first).
    counts = [split_counts(groups, 0.1, 0.1) for groups in (0, 1, 2, 3, 20)]
    assert counts == [(0, 0), (0, 0), (1, 0), (1, 1), (2, 2)]
    assert assign_splits(trajs[:1], 0.1, 0, val_fraction=0.1) == ["train"]

    (tmp_path / "traj_names.txt").write_text("no2vc_2_0\n")
    listed = assign_splits(trajs, 0.0, 0, read_split_file(tmp_path / "traj_names.txt"), val_fraction=0.3)
    assert {names[i] for i, s in enumerate(listed) if s == "test"} == {"no2vc_2_0", "no2vcF_2_0"}
    assert listed.count("val") == 2 * 3 and listed[:10] == listed[10:]  # 3 of the 9 train groups


@pytest.mark.slow
def test_convert_writes_val_and_says_which_splits_are_empty(tmp_path, caplog):
    recordings = [Synthetic(f"r{i}", "line" if i % 2 else "circle", duration_s=12.0) for i in range(4)]
    report = convert(config(tmp_path, test_fraction=0.25, val_fraction=0.25), recordings)
    counts = {split: report["splits"][split] for split in ("train", "val", "test")}
    assert [counts[split]["recordings"] for split in counts] == [2, 1, 1]
    assert [counts[split]["frames"] for split in counts] == [22, 11, 11]  # 12 poses: 11 frames each
    val = LeRobotDataset("x", root=tmp_path / "out" / "val")
    assert (val.num_episodes, val.num_frames, counts["val"]["repo_id"]) == (1, 11, "local/gnm_val")
    assert read_navigation_metadata(tmp_path / "out" / "val")["split"] == "val"
    files = json.loads((tmp_path / "out" / "conversion_report.json").read_text())["files"]
    assert sorted(f["split"] for f in files) == ["test", "train", "train", "val"]

    (tmp_path / "names.txt").write_text("r0\n")  # a split file: val is drawn from what it puts in train
    cfg = config(
        tmp_path, output_dir=tmp_path / "listed", split_file=tmp_path / "names.txt", val_fraction=0.34
    )
    split_of = {f["name"]: f["split"] for f in convert(cfg, recordings)["files"]}
    assert split_of["r0"] == "test" and sorted(split_of.values()) == ["test", "train", "train", "val"]

    with caplog.at_level("WARNING", logger="conversion.convert"):
        report = convert(config(tmp_path, output_dir=tmp_path / "one"), [Synthetic("solo", duration_s=12.0)])
    assert report["splits"]["train"]["frames"] == 11 and not (tmp_path / "one" / "val").exists()
    assert "The val split is empty" in caplog.text and "The test split is empty" in caplog.text
    assert (
        "1 train, 0 val, 0 test; too few recordings for --val_fraction=0.1 (train keeps one)" in caplog.text
    )
    with pytest.raises(ConversionError, match=r"--test_fraction \+ --val_fraction must be < 1"):
        config(tmp_path, test_fraction=0.5, val_fraction=0.5)


def test_a_recording_without_finite_positions_is_skipped_by_name(tmp_path):
    with pytest.raises(RecordingError, match="no finite odometry position"):
        sample(_streams(lambda t: np.full((len(t), 3), np.nan)), SAMPLING)
    t = np.arange(0.0, 12.0, 0.25)
    images = [np.full((48, 64, 3), 100, np.uint8)] * len(t)
    nan = np.full((len(t), 2), np.nan)
    recon, gnm = tmp_path / "recon", tmp_path / "gnm"
    recon.mkdir()
    write_recon_hdf5(recon / "jackal_good.hdf5", line(t), line(t)[:, 2], images)
    write_recon_hdf5(recon / "jackal_nan.hdf5", nan, line(t)[:, 2], images)
    write_gnm_folder(gnm / "good_0", line(t)[:, :2], line(t)[:, 2], images)
    write_gnm_folder(gnm / "nan_0", nan, line(t)[:, 2], images)
    for raw, bad in ((recon, recon / "jackal_nan.hdf5"), (gnm, gnm / "nan_0")):
        report = convert(
            config(tmp_path, source=raw.name, raw_dir=raw, output_dir=tmp_path / f"out_{raw.name}")
        )
        assert report["files_converted"] == 1
        [skipped] = report["skipped"]
        assert skipped["reason"].startswith(f"{bad}: no finite odometry position")
        assert "48 messages" in skipped["reason"] and "IndexError" not in skipped["reason"]
        with pytest.raises(ConversionError, match=f"^{bad}: no finite odometry position"):
            convert(
                config(tmp_path, source=raw.name, raw_dir=bad, output_dir=tmp_path / "x", on_error="fail")
            )


@pytest.mark.slow
def test_convert_writes_the_contract_and_reports_what_it_left_out(tmp_path):
    recordings = [
        Synthetic("circle_a"),
        Synthetic("line_b", path_name="line"),
        Synthetic("circle_c", undecodable=(150,)),  # image at t = 15 s
        Synthetic("short_d", duration_s=5.0),
        Synthetic("broken_e", error="/raw/broken_e: truncated file"),
    ]
    report = convert(config(tmp_path, test_fraction=0.4, min_segment_frames=6), recordings)
    out = tmp_path / "out"
    files = {f["name"]: f for f in json.loads((out / "conversion_report.json").read_text())["files"]}
    assert files["broken_e"]["status"] == "failed" and "truncated" in files["broken_e"]["reason"]
    assert files["short_d"]["status"] == "empty"
    assert {s["name"] for s in report["skipped"]} == {"broken_e", "short_d"}
    assert files["circle_c"]["episodes"] == 2 and "does not decode" in files["circle_c"]["faults"][0]
    assert (
        set(report["seconds"]) >= {"decoding", "resampling", "encoding"} and report["frames_per_second"] > 0
    )

    path_of = lambda name: line if name.startswith("line") else circle  # noqa: E731
    for split in ("train", "val", "test"):
        root = out / split
        navigation = read_navigation_metadata(root)
        assert navigation["history_length"] == 8 and navigation["split"] == split
        assert navigation["goal_horizon_s"] == 30.0 and navigation["goal_horizon_steps"] == 30
        assert navigation["source"] == "gnm" and "x forward, y left" in navigation["frame"]
        assert "final pose is no frame" in navigation["episode_end"]
        card = (root / "README.md").read_text()
        assert "observation.state" in card and "30.0 s (30 frames)" in card and "zero" not in card
        dataset = LeRobotDataset("x", root=root)
        counts = report["splits"][split]
        assert (counts["frames"], counts["episodes"]) == (dataset.num_frames, dataset.num_episodes)
        assert_contract(root, path_of)
        assert_actions_reach_next_poses(
            root, final_poses(root, lambda name, t: path_of(name)(np.array([t]))[0])
        )
    splits = {name: f["split"] for name, f in files.items()}  # drawn among the 3 converted recordings
    assert splits == {
        "circle_a": "val",
        "line_b": "test",
        "circle_c": "train",
        "short_d": None,
        "broken_e": None,
    }
    assert files["circle_a"]["frames"] == 29 and files["circle_c"]["frames"] == 14 + 13  # 30 poses, 15 + 14


def test_fail_mode_stops_with_one_line_and_leaves_nothing(tmp_path):
    recordings = [Synthetic("broken", error="/raw/broken.bag: cannot read bag (EOFError)"), Synthetic("good")]
    with pytest.raises(ConversionError, match="cannot read bag") as err:
        convert(config(tmp_path, on_error="fail"), recordings)
    assert "\n" not in str(err.value)
    assert not any(p.name.startswith("out") for p in tmp_path.iterdir())
    with pytest.raises(ConversionError, match="odometry jumps"):
        bad = Synthetic("jumpy")
        bad.read_streams = lambda: _streams(lambda t: line(t) + 30.0 * (t >= 10)[:, None])
        convert(config(tmp_path, on_error="fail"), [bad])


@pytest.mark.slow
def test_output_is_atomic_and_reruns_clean_up(tmp_path, monkeypatch):
    out = tmp_path / "out"
    stale = tmp_path / "out.partial-999999999"  # a killed run's folder: its process is gone
    (stale / "shards").mkdir(parents=True)
    (stale / "autotraces-partial.txt").write_text("")
    similar = tmp_path / "out.partial-notes"  # a user's folder of a similar name: never touched
    similar.mkdir()
    (out / "train" / "meta").mkdir(parents=True)  # a run killed while moving: splits, no report
    (out / "train" / NAVIGATION_METADATA).write_text("{}")
    with pytest.raises(ConversionError, match="already holds train; pass --overwrite=true"):
        convert(config(tmp_path, test_fraction=0.0), [Synthetic("a", duration_s=12.0)])
    convert(config(tmp_path, test_fraction=0.0, overwrite=True), [Synthetic("a", duration_s=12.0)])
    assert not stale.exists() and (out / "conversion_report.json").is_file() and not (out / "test").exists()
    assert LeRobotDataset("x", root=out / "train").num_episodes == 1
    with pytest.raises(ConversionError, match="--overwrite=true"):
        convert(config(tmp_path, test_fraction=0.0), [Synthetic("b")])
    monkeypatch.setattr("conversion.merge.FAN_IN", 2)  # 5 shards merge as 5 -> 3 -> 2 -> 1, in order
    recordings = [Synthetic(f"r{i}", "line" if i % 2 else "circle", duration_s=12.0) for i in range(5)]
    convert(config(tmp_path, test_fraction=0.0, val_fraction=0.0, overwrite=True), recordings)
    sources = [json.loads(line) for line in (out / "train" / EPISODE_SOURCES).read_text().splitlines()]
    assert [source["recording"] for source in sources] == ["r0", "r1", "r2", "r3", "r4"]
    data = columns(out / "train")
    first_x = data["pose"][np.flatnonzero(data["frame_index"] == 0), 0]
    np.testing.assert_allclose(first_x, [0.0, 3.0, 0.0, 3.0, 0.0], atol=1e-4)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "out.partial-notes"]


def _spot_bag(path: Path, robot: str, seconds: float = 16.0) -> Path:
    image_times = np.arange(0.0, seconds, 0.2)  # 5 Hz camera, 20 Hz odometry: different rates
    pose_times = np.arange(0.01, seconds, 0.05)
    images = [np.full((72, 128, 3), (i * 7) % 256, np.uint8) for i in range(len(image_times))]
    return write_scand_bag(path, robot, image_times, images, pose_times, circle(pose_times))


@pytest.mark.slow
def test_scand_bags_convert_in_parallel_and_bad_bags_are_named(tmp_path):
    raw = tmp_path / "raw"
    raw.mkdir()
    for name, robot in [("A_Spot_x", "spot"), ("B_Jackal_y", "jackal"), ("C_Spot_z", "spot")]:
        _spot_bag(raw / f"{name}.bag", robot)
    good = _spot_bag(raw / "D_Spot_cut.bag", "spot").read_bytes()
    (raw / "D_Spot_cut.bag").write_bytes(good[: len(good) // 2])
    pose_times = np.arange(0.0, 16.0, 0.05)
    write_scand_bag(raw / "E_Spot_noimg.bag", "spot", [], [], pose_times, circle(pose_times))
    cfg = config(tmp_path, source="scand", raw_dir=raw, workers=2, test_fraction=0.34, min_segment_frames=5)
    report = convert(cfg)
    skipped = {s["name"]: s["reason"] for s in report["skipped"]}
    assert set(skipped) == {"D_Spot_cut", "E_Spot_noimg"} and all(skipped.values())
    assert report["files_converted"] == 3
    robots = {f["name"]: f.get("robot") for f in report["files"]}
    assert robots["A_Spot_x"] == "spot" and robots["B_Jackal_y"] == "jackal"
    totals = [report["splits"][s]["frames"] for s in ("train", "val", "test")]
    assert all(totals) and sum(totals) == 3 * 15  # 16 poses (0.2 .. 15.2 s) each: 15 frames
    for split in ("train", "val", "test"):
        assert_contract(tmp_path / "out" / split, lambda name: circle)  # header stamps, quaternion yaw
    # The last frame of each episode reaches the bag's own odometry at the episode's end.
    odometry = raw_odometry(
        {name: ScandBag(raw / f"{name}.bag") for name in ("A_Spot_x", "B_Jackal_y", "C_Spot_z")}
    )
    for split in ("train", "val", "test"):
        root = tmp_path / "out" / split
        frames = assert_actions_reach_next_poses(root, final_poses(root, odometry))
        assert frames == report["splits"][split]["frames"]


@pytest.mark.slow
def test_recon_and_gostanford_files_convert(tmp_path):
    t = np.arange(0.0, 12.0, 0.25)  # 4 Hz, the default native rate
    images = [np.full((48, 64, 3), 100, np.uint8)] * len(t)
    recon = tmp_path / "recon"
    recon.mkdir()
    write_recon_hdf5(recon / "jackal_2019-12-19-14-24-48_0_r00.hdf5", line(t), line(t)[:, 2], images)
    broken = list(images)
    broken[24] = b"\xff\xd8 not a jpeg"
    write_recon_hdf5(recon / "jackal_2019-12-19-14-30-00_1_r01.hdf5", circle(t), circle(t)[:, 2], broken)
    report = convert(config(tmp_path, source="recon", raw_dir=recon, test_fraction=0.5, min_segment_frames=3))
    files = {f["name"]: f for f in report["files"]}
    assert files["jackal_2019-12-19-14-30-00_1_r01"]["episodes"] == 2
    assert report["splits"]["train"]["robot"] == "jackal"
    assert report["splits"]["val"] == {"written": False, "recordings": 0, "episodes": 0, "frames": 0}
    assert not (tmp_path / "out" / "val").exists()  # 2 recordings: one for train, one for test
    odometry = raw_odometry({p.stem: ReconFile(p, 4.0) for p in recon.glob("*.hdf5")})
    for split in ("train", "test"):
        assert_actions_reach_next_poses(
            tmp_path / "out" / split, final_poses(tmp_path / "out" / split, odometry)
        )

    gnm = tmp_path / "go_stanford"
    for i, name in enumerate(["no1vc_7_0", "no1vcF_7_0", "no2vc_3_1", "no2vcF_3_1"]):
        pos = circle(t) if i < 2 else line(t)
        write_gnm_folder(
            gnm / name, pos[:, :2], pos[:, 2], images, object_dtype=i % 2 == 1, yaw_column=i == 3
        )
    cfg = config(tmp_path, source="gostanford", raw_dir=gnm, output_dir=tmp_path / "gs", test_fraction=0.5)
    report = convert(cfg)
    split_of = {f["name"]: f["split"] for f in report["files"]}
    assert split_of["no1vc_7_0"] == split_of["no1vcF_7_0"] != split_of["no2vc_3_1"] == split_of["no2vcF_3_1"]
    assert report["files_converted"] == 4 and report["frames"] == 4 * 11  # 12 poses: 11 frames each
    odometry = raw_odometry({p.name: GnmTrajectory(p, 4.0) for p in gnm.iterdir()})
    for split in ("train", "test"):
        assert_actions_reach_next_poses(
            tmp_path / "gs" / split, final_poses(tmp_path / "gs" / split, odometry)
        )


def test_cli_fails_with_a_one_line_message(tmp_path, capsys):
    (tmp_path / "bad.bag").write_bytes(b"#ROSBAG V2.0\n garbage")
    args = ["--source=scand", f"--raw_dir={tmp_path}", f"--output_dir={tmp_path / 'out'}", "--on_error=fail"]
    message = refusal(capsys, main, args)
    assert message.startswith("autotraces-convert: ") and "bad" in message


@pytest.mark.slow
def test_lerobot_train_act_on_a_converted_video_dataset(tmp_path):
    recordings = [Synthetic("a"), Synthetic("b", path_name="line")]
    convert(config(tmp_path, use_videos=True, test_fraction=0.5), recordings)
    root = tmp_path / "out" / "train"
    assert LeRobotDataset("x", root=root)[3]["observation.images.front"].shape == (3, 120, 160)
    result = subprocess.run(
        [
            str(BIN / "lerobot-train"),
            "--policy.type=act",
            "--policy.pretrained_backbone_weights=null",
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            "--dataset.repo_id=x",
            f"--dataset.root={root}",
            f"--output_dir={tmp_path / 'train'}",
            "--steps=2",
            "--batch_size=2",
            "--num_workers=0",
        ],
        capture_output=True,
        text=True,
        env=dict(os.environ, HF_HUB_OFFLINE="1"),
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]


def test_push_to_hub_pushes_each_split_with_lerobots_push_and_the_autotraces_card(
    tmp_path, monkeypatch, capsys
):
    """The network boundary is replaced: the Hub API calls record the commits they would make."""
    import huggingface_hub
    import huggingface_hub.repocard

    uploads, cards, pushed_sources = {}, {}, {}

    def upload_folder(self, *, repo_id, folder_path, **kwargs):
        uploads[repo_id] = sorted(p.relative_to(folder_path).as_posix() for p in Path(folder_path).rglob("*"))
        pushed_sources[repo_id] = (Path(folder_path) / EPISODE_SOURCES).read_text()

    def upload_file(*, path_or_fileobj, path_in_repo, repo_id, **kwargs):
        cards[repo_id] = Path(path_or_fileobj).read_text()

    monkeypatch.setattr(huggingface_hub.HfApi, "create_repo", lambda self, repo_id, **kw: repo_id)
    monkeypatch.setattr(huggingface_hub.HfApi, "upload_folder", upload_folder)
    monkeypatch.setattr(huggingface_hub.HfApi, "create_tag", lambda self, *a, **kw: None)
    monkeypatch.setattr(huggingface_hub.HfApi, "delete_tag", lambda self, *a, **kw: None)
    monkeypatch.setattr(huggingface_hub.repocard, "upload_file", upload_file)
    monkeypatch.setattr(huggingface_hub.repocard.RepoCard, "validate", lambda self, **kw: None)  # a Hub call
    t = np.arange(0.0, 12.0, 0.25)
    images = [np.full((48, 64, 3), 100, np.uint8)] * len(t)
    for i in range(2):
        write_gnm_folder(tmp_path / "raw" / f"walk{i}", line(t)[:, :2], line(t)[:, 2], images)
    args = ["--source=gnm", f"--raw_dir={tmp_path / 'raw'}", f"--output_dir={tmp_path / 'out'}"]
    assert "needs --repo_id" in refusal(capsys, main, [*args, "--push_to_hub=true"])
    main([*args, "--push_to_hub=true", "--repo_id=someone/walks", "--test_fraction=0.5", "--val_fraction=0"])
    assert set(uploads) == {"someone/walks_train", "someone/walks_test"}
    assert "meta/navigation.json" in uploads["someone/walks_train"]
    assert "AutoTraces navigation contract" in cards["someone/walks_test"]
    test_card = cards["someone/walks_test"]
    assert "- navigation" in test_card and "The **test** split" in test_card
    # The Hub gets each recording relative to the raw folder; the local split keeps the path it was read from.
    for split in ("train", "test"):
        pushed = [json.loads(line) for line in pushed_sources[f"someone/walks_{split}"].splitlines()]
        local_file = tmp_path / "out" / split / EPISODE_SOURCES
        local = [json.loads(line) for line in local_file.read_text().splitlines()]
        assert str(tmp_path) not in pushed_sources[f"someone/walks_{split}"]
        assert [e["path"] for e in pushed] == [e["recording"] for e in pushed]  # raw/walk0 -> "walk0"
        assert [e["path"] for e in local] == [str(tmp_path / "raw" / e["recording"]) for e in local]
        assert [{**e, "path": None} for e in pushed] == [{**e, "path": None} for e in local]
    assert not list((tmp_path / "out").glob(".*"))  # the staged copies are gone


def test_overwrite_never_replaces_a_split_folder_that_is_not_a_conversion(tmp_path):
    out = tmp_path / "out"
    mine = out / "train" / "notes.txt"  # e.g. --output_dir at a project folder with a train/ of its own
    mine.parent.mkdir(parents=True)
    mine.write_text("keep")
    for overwrite in (False, True):
        with pytest.raises(ConversionError, match="not a conversion output"):
            convert(config(tmp_path, test_fraction=0.0, overwrite=overwrite), [Synthetic("a")])
    assert mine.read_text() == "keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
