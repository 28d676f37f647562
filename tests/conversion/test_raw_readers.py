"""Raw-format readers on genuine-format files (written by the world's raw_writers), healthy and broken."""

import os
import pickle

import h5py
import numpy as np
import pytest
from rosbags.rosbag1 import Reader, Writer
from rosbags.typesys import Stores, get_typestore

from conversion.gnm import GnmTrajectory, discover_gnm_trajectories, gnm_split_group
from conversion.recon import ReconFile
from conversion.recording import RecordingError
from conversion.scand import MAIN_TOPICS, ScandBag, image_topic_rank
from lerobot_autotraces.world.raw_writers import (
    RECORD_LATENCY_S,
    write_gnm_folder,
    write_recon_hdf5,
    write_scand_bag,
)

T0 = 1_636_000_000.0  # SCAND-era epoch seconds: stamps must survive float64 at this magnitude
BROKEN_JPEG = b"\xff\xd8\xff\xe0 this is not a JPEG"


def _images(n: int) -> list[np.ndarray]:
    """Smooth, frame-dependent RGB images (JPEG keeps them close)."""
    yy, xx = np.mgrid[0:48, 0:64]
    return [
        np.stack([xx * 3 + i, yy * 4, np.full_like(xx, 10 * i % 200)], -1).astype(np.uint8) for i in range(n)
    ]


def _circle(times: np.ndarray) -> np.ndarray:
    """A robot driving a 2 m circle at 0.5 rad/s; yaw wraps past +-pi."""
    phase = 0.5 * (times - T0)
    yaw = np.angle(np.exp(1j * (phase + np.pi / 2)))
    return np.column_stack([2 * np.cos(phase), 2 * np.sin(phase), yaw])


def _scene(duration: float = 8.0, image_hz: float = 10.0, odom_hz: float = 30.0):
    image_times = T0 + np.arange(0, duration, 1 / image_hz)
    pose_times = T0 + 0.013 + np.arange(0, duration, 1 / odom_hz)
    return image_times, _images(len(image_times)), pose_times, _circle(pose_times)


def _angle_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(np.angle(np.exp(1j * (a - b)))).max())


def _assert_images_close(got: list, want: list) -> None:
    assert len(got) == len(want)
    for g, w in zip(got, want, strict=True):
        assert g is not None and g.shape == w.shape and g.dtype == np.uint8
        assert np.abs(g.astype(int) - w).mean() < 3.0


# ---------------------------------------------------------------- SCAND


@pytest.mark.parametrize(
    ("robot", "filename", "expected_robot"),
    [("spot", "A_Spot_AHG_Library_Fri_Nov_5_21.bag", "spot"), ("jackal", "recording_0003.bag", "jackal")],
)
def test_scand_round_trip(tmp_path, robot, filename, expected_robot):
    image_times, images, pose_times, poses = _scene()
    path = write_scand_bag(tmp_path / filename, robot, image_times, images, pose_times, poses)
    bag = ScandBag(path)
    assert (bag.name, bag.source, bag.split_group) == (path.stem, "scand", path.stem)
    streams = bag.read_streams()
    assert (bag.image_topic, bag.odom_topic) == (MAIN_TOPICS[robot].image, MAIN_TOPICS[robot].odom)
    assert bag.robot == expected_robot  # from the file name for Spot, from the topics for this Jackal
    np.testing.assert_allclose(streams.image_times, image_times, rtol=0, atol=1e-6)
    np.testing.assert_allclose(streams.pose_times, pose_times, rtol=0, atol=1e-6)
    np.testing.assert_allclose(streams.poses[:, :2], poses[:, :2], rtol=0, atol=1e-9)
    assert _angle_error(streams.poses[:, 2], poses[:, 2]) < 1e-9
    assert streams.dropped == []
    wanted = [7, 0, 79, 7, 41]
    _assert_images_close(bag.load_images(wanted), [images[i] for i in wanted])
    assert bag.load_images([]) == []
    with pytest.raises(IndexError):
        bag.load_images([80])


def test_scand_zero_header_stamps_use_record_time(tmp_path):
    image_times, images, pose_times, poses = _scene(duration=2.0)
    path = write_scand_bag(
        tmp_path / "A_Spot_x.bag", "spot", image_times, images, pose_times, poses, header_stamps=False
    )
    streams = ScandBag(path).read_streams()
    np.testing.assert_allclose(streams.image_times, image_times + RECORD_LATENCY_S, rtol=0, atol=1e-6)
    np.testing.assert_allclose(streams.pose_times, pose_times + RECORD_LATENCY_S, rtol=0, atol=1e-6)


@pytest.mark.parametrize(
    ("robot", "image_topic", "odom_topic"),
    [
        ("jackal", "/left/image_color/compressed", "/jackal_velocity_controller/odom"),
        ("spot", "/spot/camera/frontleft/image/compressed", "/odometry/filtered"),
    ],
)
def test_scand_fallback_topics(tmp_path, robot, image_topic, odom_topic):
    image_times, images, pose_times, poses = _scene(duration=2.0)
    path = write_scand_bag(
        tmp_path / f"B_{robot}_fallback.bag", robot, image_times, images, pose_times, poses,
        image_topic=image_topic, odom_topic=odom_topic,
    )  # fmt: skip
    bag = ScandBag(path)
    streams = bag.read_streams()
    assert (bag.image_topic, bag.odom_topic, bag.robot) == (image_topic, odom_topic, robot)
    assert len(streams.image_times) == len(images) and len(streams.poses) == len(poses)
    _assert_images_close(bag.load_images([3]), [images[3]])


def test_image_topic_rank_prefers_front_cameras():
    assert image_topic_rank("/image_raw/compressed") == 0
    assert image_topic_rank("/spot/camera/frontleft/image/compressed") == 1
    assert image_topic_rank("/left/image_color/compressed") == 2
    for side_or_back in ("/spot/camera/left/image/compressed", "/spot/camera/back/image/compressed"):
        assert image_topic_rank(side_or_back) is None


def test_scand_without_usable_image_topic(tmp_path):
    image_times, images, pose_times, poses = _scene(duration=1.0)
    path = write_scand_bag(
        tmp_path / "A_Spot_back_only.bag", "spot", image_times, images, pose_times, poses,
        image_topic="/spot/camera/back/image/compressed", extra_topics=False,
    )  # fmt: skip
    with pytest.raises(
        RecordingError, match=r"A_Spot_back_only\.bag: no usable image topic .*camera/back"
    ) as err:
        ScandBag(path).read_streams()
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("empty", ["image", "odometry"])
def test_scand_empty_topic(tmp_path, empty):
    image_times, images, pose_times, poses = _scene(duration=1.0)
    if empty == "image":
        image_times, images = [], []
    else:
        pose_times, poses = [], np.zeros((0, 3))
    path = write_scand_bag(tmp_path / "A_Spot_empty.bag", "spot", image_times, images, pose_times, poses)
    with pytest.raises(RecordingError, match=rf"A_Spot_empty\.bag: {empty} topic /\S+ has no messages"):
        ScandBag(path).read_streams()


@pytest.mark.parametrize("damage", ["half", "tail", "empty", "garbage", "missing"])
def test_scand_truncated_or_corrupt_bag(tmp_path, damage):
    image_times, images, pose_times, poses = _scene(duration=2.0)
    path = write_scand_bag(tmp_path / "A_Spot_broken.bag", "spot", image_times, images, pose_times, poses)
    data = path.read_bytes()
    replacement = {
        "half": data[: len(data) // 2],
        "tail": data[:-10],
        "empty": b"",
        "garbage": b"#ROSBAG V2.0\n" + np.random.default_rng(0).bytes(4000),
    }
    if damage == "missing":
        path.unlink()
    else:
        path.write_bytes(replacement[damage])
    for read in (ScandBag(path).read_streams, lambda: ScandBag(path).load_images([0])):
        with pytest.raises(RecordingError, match=r"A_Spot_broken\.bag: ") as err:
            read()
        assert "\n" not in str(err.value)


def test_scand_undecodable_jpeg_gives_none(tmp_path):
    image_times, images, pose_times, poses = _scene(duration=1.0)
    stored = [BROKEN_JPEG if i == 4 else image for i, image in enumerate(images)]
    path = write_scand_bag(tmp_path / "A_Spot_bad_frame.bag", "spot", image_times, stored, pose_times, poses)
    bag = ScandBag(path)
    assert len(bag.read_streams().image_times) == len(images)
    got = bag.load_images([3, 4, 5])
    assert got[1] is None
    _assert_images_close([got[0], got[2]], [images[3], images[5]])


def test_scand_undeserialisable_messages(tmp_path):
    """A garbled odometry message is dropped (and reported); a garbled image keeps its slot and gives None."""
    image_times, images, pose_times, poses = _scene(duration=1.0)
    source = write_scand_bag(tmp_path / "good.bag", "spot", image_times, images, pose_times, poses)
    path = tmp_path / "A_Spot_garbled.bag"
    with Reader(source) as reader, Writer(path) as writer:
        store = get_typestore(Stores.ROS1_NOETIC)
        out = {
            c.topic: writer.add_connection(c.topic, c.msgtype, typestore=store) for c in reader.connections
        }
        seen: dict[str, int] = {}
        for conn, ns, raw in reader.messages():
            seen[conn.topic] = seen.get(conn.topic, 0) + 1
            garble = conn.topic in ("/odom", "/image_raw/compressed") and seen[conn.topic] == 3
            writer.write(out[conn.topic], ns, raw[:9] if garble else raw)
    bag = ScandBag(path)
    streams = bag.read_streams()
    assert len(streams.poses) == len(poses) - 1 and streams.dropped == [
        "/odom: 1 undeserialisable message(s)"
    ]
    np.testing.assert_allclose(streams.poses[2:, :2], poses[3:, :2], rtol=0, atol=1e-9)
    assert len(streams.image_times) == len(images)
    assert bag.load_images([2]) == [None]


# ---------------------------------------------------------------- RECON


def _recon_inputs(count: int = 12):
    t = np.arange(count) / 4.0
    positions = np.column_stack([np.cos(t), np.sin(t), np.full(count, 0.1)])
    return positions, np.angle(np.exp(1j * (t + np.pi / 2))), _images(count)


def test_recon_round_trip(tmp_path):
    positions, yaw, images = _recon_inputs()
    path = write_recon_hdf5(tmp_path / "jackal_2019-12-19-14-24-48_0_r00.hdf5", positions, yaw, images)
    with h5py.File(path) as f:  # genuine layout: fixed-length strings, shorter JPEGs NUL-padded
        stored = f["images/rgb_left"]
        assert stored.dtype.kind == "S" and min(map(len, stored[:])) < stored.dtype.itemsize
    recording = ReconFile(path, native_fps=4.0)
    assert (recording.name, recording.source, recording.robot) == (path.stem, "recon", "jackal")
    streams = recording.read_streams()
    np.testing.assert_allclose(streams.image_times, np.arange(12) / 4.0)
    np.testing.assert_array_equal(streams.pose_times, streams.image_times)
    np.testing.assert_allclose(streams.poses, np.column_stack([positions[:, :2], yaw]), rtol=0, atol=1e-9)
    _assert_images_close(recording.load_images([11, 0, 11]), [images[11], images[0], images[11]])


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        ("garbage", r"cannot open HDF5 file"),
        ("truncated", r"cannot open HDF5 file"),
        ("no_yaw", r"jackal/yaw is missing"),
        ("short_images", r"images/rgb_left has 11 images but jackal/position has 12"),
        ("short_yaw", r"jackal/yaw has shape \(10,\)"),
    ],
)
def test_recon_broken_files(tmp_path, damage, message):
    path = write_recon_hdf5(tmp_path / "jackal_broken.hdf5", *_recon_inputs())
    if damage == "garbage":
        path.write_bytes(np.random.default_rng(0).bytes(3000))
    elif damage == "truncated":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    else:
        with h5py.File(path, "a") as f:
            if damage == "no_yaw":
                del f["jackal/yaw"]
            elif damage == "short_images":
                kept = f["images/rgb_left"][:11]
                del f["images/rgb_left"]
                f["images/rgb_left"] = kept
            else:
                del f["jackal/yaw"]
                f["jackal/yaw"] = np.zeros(10)
    with pytest.raises(RecordingError, match=rf"jackal_broken\.hdf5: .*{message}") as err:
        ReconFile(path, native_fps=4.0).read_streams()
    assert "\n" not in str(err.value)


def test_recon_undecodable_jpeg_gives_none(tmp_path):
    positions, yaw, images = _recon_inputs()
    stored = [BROKEN_JPEG if i == 2 else image for i, image in enumerate(images)]
    recording = ReconFile(
        write_recon_hdf5(tmp_path / "jackal_bad.hdf5", positions, yaw, stored), native_fps=3.0
    )
    got = recording.load_images([1, 2])
    assert got[1] is None
    _assert_images_close(got[:1], images[1:2])


# ---------------------------------------------------------------- GoStanford / GNM


@pytest.mark.parametrize(
    ("object_dtype", "yaw_column", "protocol"),
    [(False, False, 4), (True, False, 2), (False, True, 5), (True, True, 3)],
)
def test_gnm_round_trip(tmp_path, object_dtype, yaw_column, protocol):
    positions, yaw, images = _recon_inputs(9)
    folder = write_gnm_folder(
        tmp_path / "go_stanford" / "no10vc_10_0", positions[:, :2], yaw, images,
        object_dtype=object_dtype, yaw_column=yaw_column, protocol=protocol,
    )  # fmt: skip
    trajectory = GnmTrajectory(folder, native_fps=4.0, source="gostanford")
    assert (trajectory.name, trajectory.source, trajectory.split_group) == (
        "no10vc_10_0",
        "gostanford",
        "no10vc_10_0",
    )
    streams = trajectory.read_streams()
    assert streams.poses.dtype == np.float64
    np.testing.assert_allclose(streams.image_times, np.arange(9) / 4.0)
    np.testing.assert_allclose(streams.poses, np.column_stack([positions[:, :2], yaw]), rtol=0, atol=1e-12)
    _assert_images_close(trajectory.load_images([8, 0]), [images[8], images[0]])


def test_gnm_twin_rule_and_discovery(tmp_path):
    names = {"no10vc_10_0", "no10vcF_10_0", "soloF_1_0", "F_2_0", "hallway_3_1"}
    assert gnm_split_group("no10vcF_10_0", names) == "no10vc_10_0"
    assert gnm_split_group("no10vc_10_0", names) == "no10vc_10_0"
    assert gnm_split_group("soloF_1_0", names) == "soloF_1_0"  # no twin
    assert gnm_split_group("F_2_0", names) == "F_2_0"
    positions, yaw, images = _recon_inputs(3)
    for name in sorted(names):
        write_gnm_folder(tmp_path / "go_stanford" / name, positions[:, :2], yaw, images)
    found = discover_gnm_trajectories(tmp_path)
    assert [p.name for p in found] == sorted(names)
    twin = GnmTrajectory(tmp_path / "go_stanford" / "no10vcF_10_0", native_fps=4.0, all_names=names)
    assert (twin.name, twin.split_group) == ("no10vcF_10_0", "no10vc_10_0")


class _Exploit:
    """Pickles as a call of os.system: what a hostile traj_data.pkl looks like."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def test_gnm_malicious_pickle_is_refused_without_running(tmp_path):
    positions, yaw, images = _recon_inputs(3)
    folder = write_gnm_folder(tmp_path / "evil_0", positions[:, :2], yaw, images)
    marker = tmp_path / "pwned"
    (folder / "traj_data.pkl").write_bytes(pickle.dumps({"position": _Exploit(marker), "yaw": yaw}))
    with pytest.raises(
        RecordingError, match=r"evil_0/traj_data\.pkl: refusing to unpickle (posix|os|nt)\.system"
    ):
        GnmTrajectory(folder, native_fps=4.0).read_streams()
    assert not marker.exists()


@pytest.mark.parametrize("damage", ["missing_image", "truncated_pickle", "not_a_dict"])
def test_gnm_broken_folders(tmp_path, damage):
    positions, yaw, images = _recon_inputs(5)
    folder = write_gnm_folder(tmp_path / "traj_broken", positions[:, :2], yaw, images)
    pkl = folder / "traj_data.pkl"
    if damage == "missing_image":
        (folder / "3.jpg").unlink()
    elif damage == "truncated_pickle":
        pkl.write_bytes(pkl.read_bytes()[:40])
    else:
        pkl.write_bytes(pickle.dumps([1.0, 2.0]))
    with pytest.raises(RecordingError, match=r"traj_broken") as err:
        GnmTrajectory(folder, native_fps=4.0).read_streams()
    assert "\n" not in str(err.value)


def test_gnm_undecodable_jpeg_gives_none(tmp_path):
    positions, yaw, images = _recon_inputs(5)
    folder = write_gnm_folder(tmp_path / "traj_bad", positions[:, :2], yaw, images)
    (folder / "2.jpg").write_bytes(BROKEN_JPEG)
    trajectory = GnmTrajectory(folder, native_fps=4.0)
    assert len(trajectory.read_streams().image_times) == 5
    got = trajectory.load_images([2, 4])
    assert got[0] is None
    _assert_images_close(got[1:], images[4:])
