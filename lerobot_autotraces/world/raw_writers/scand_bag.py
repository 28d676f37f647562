"""Write ROS1 bags laid out like SCAND recordings (real CompressedImage / Odometry messages, via rosbags)."""

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_typestore

from conversion.scand import IMAGE_TYPE, MAIN_TOPICS, ODOM_TYPE

from .images import encode_image

# A recorder stores messages a few milliseconds after their header stamp.
RECORD_LATENCY_S = 0.004
# Frame ids and the other topics each robot's bags carry (a few of those the notes list).
_FRAMES = {"spot": ("odom", "body", "camera"), "jackal": ("odom", "base_link", "camera_rgb_optical_frame")}
_JOY_TOPIC = {"spot": "/joystick", "jackal": "/bluetooth_teleop/joy"}
_DISTRACTOR_IMAGE_TOPIC = "/spot/camera/back/image/compressed"
_NAVSAT_TOPIC = "/navsat/fix"


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def _body_twist(times: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """(forward, lateral, yaw rate) by finite differences, in the body frame as odometry reports them."""
    if len(times) < 2:
        return np.zeros((len(times), 3))
    vx, vy = np.gradient(poses[:, 0], times), np.gradient(poses[:, 1], times)
    yaw = poses[:, 2]
    forward = np.cos(yaw) * vx + np.sin(yaw) * vy
    lateral = -np.sin(yaw) * vx + np.cos(yaw) * vy
    return np.column_stack([forward, lateral, np.gradient(np.unwrap(yaw), times)])


class _Messages:
    """Builds ROS1 Noetic messages and collects them as (record time ns, topic, serialised bytes)."""

    def __init__(self, header_stamps: bool) -> None:
        self.store = get_typestore(Stores.ROS1_NOETIC)
        self.header_stamps = header_stamps
        self.records: list[tuple[int, str, memoryview]] = []
        self.topics: dict[str, str] = {}

    def header(self, t: float, frame_id: str) -> object:
        ns = _ns(t) if self.header_stamps else 0
        stamp = self.store.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
        return self.store.types["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame_id)

    def add(self, topic: str, msgtype: str, t: float, **fields: object) -> None:
        self.declare(topic, msgtype)
        msg = self.store.types[msgtype](**fields)
        self.records.append((_ns(t + RECORD_LATENCY_S), topic, self.store.serialize_ros1(msg, msgtype)))

    def declare(self, topic: str, msgtype: str) -> None:
        """Register a topic's connection, even if it gets no message."""
        self.topics.setdefault(topic, msgtype)

    def image(self, topic: str, t: float, frame_id: str, jpeg: bytes) -> None:
        self.add(
            topic,
            IMAGE_TYPE,
            t,
            header=self.header(t, frame_id),
            format="jpeg",
            data=np.frombuffer(jpeg, dtype=np.uint8),
        )

    def odometry(
        self, topic: str, t: float, frames: tuple[str, str], pose: np.ndarray, twist: np.ndarray
    ) -> None:
        types = self.store.types
        x, y, yaw = (float(v) for v in pose)
        geometry = types["geometry_msgs/msg/Pose"](
            position=types["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
            orientation=types["geometry_msgs/msg/Quaternion"](
                x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
            ),
        )
        velocity = types["geometry_msgs/msg/Twist"](
            linear=types["geometry_msgs/msg/Vector3"](x=float(twist[0]), y=float(twist[1]), z=0.0),
            angular=types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=float(twist[2])),
        )
        self.add(
            topic,
            ODOM_TYPE,
            t,
            header=self.header(t, frames[0]),
            child_frame_id=frames[1],
            pose=types["geometry_msgs/msg/PoseWithCovariance"](pose=geometry, covariance=np.zeros(36)),
            twist=types["geometry_msgs/msg/TwistWithCovariance"](twist=velocity, covariance=np.zeros(36)),
        )

    def extras(self, robot: str, start: float, stop: float) -> None:
        """Joystick at 2 Hz plus, for Spot, a back camera and, for the Jackal, GPS fixes at 1 Hz."""
        joy = _JOY_TOPIC[robot]
        for t in np.arange(start, stop, 0.5):
            self.add(
                joy,
                "sensor_msgs/msg/Joy",
                t,
                header=self.header(t, ""),
                axes=np.zeros(4, np.float32),
                buttons=np.zeros(8, np.int32),
            )
        if robot == "spot":
            back = encode_image(np.full((8, 8, 3), 90, np.uint8))
            for t in np.arange(start, stop, 1.0):
                self.image(_DISTRACTOR_IMAGE_TOPIC, t, "back", back)
            return
        status = self.store.types["sensor_msgs/msg/NavSatStatus"](status=0, service=1)
        for t in np.arange(start, stop, 1.0):
            self.add(
                _NAVSAT_TOPIC,
                "sensor_msgs/msg/NavSatFix",
                t,
                header=self.header(t, "gps"),
                status=status,
                latitude=30.2862,
                longitude=-97.7394,
                altitude=150.0,
                position_covariance=np.zeros(9),
                position_covariance_type=0,
            )


def write_scand_bag(
    path: Path | str,
    robot: str,
    image_times: Sequence[float],
    images: Sequence[np.ndarray | bytes],
    pose_times: Sequence[float],
    poses: np.ndarray,
    *,
    extra_topics: bool = True,
    image_topic: str | None = None,
    odom_topic: str | None = None,
    header_stamps: bool = True,
) -> Path:
    """Write a bag laid out like a SCAND recording of `robot` ("spot" or "jackal") and return its path.

    Images (RGB uint8, JPEG-encoded here; bytes are stored as they are) and odometry poses (M, 3: x, y, yaw)
    go on the robot's topics unless others are named, each at its own times; an empty sequence leaves its
    topic declared but without messages. Record times trail header stamps by RECORD_LATENCY_S; with
    `header_stamps=False` the stamps are zero, as from drivers that never fill them.
    """
    if robot not in MAIN_TOPICS:
        raise ValueError(f"robot must be one of {sorted(MAIN_TOPICS)}, not {robot!r}")
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    image_times, pose_times = np.asarray(image_times, np.float64), np.asarray(pose_times, np.float64)
    if len(images) != len(image_times) or len(poses) != len(pose_times):
        raise ValueError("need one time per image and one time per pose")
    image_topic = image_topic or MAIN_TOPICS[robot].image
    odom_topic = odom_topic or MAIN_TOPICS[robot].odom
    odom_frame, child_frame, camera_frame = _FRAMES[robot]

    messages = _Messages(header_stamps)
    messages.declare(image_topic, IMAGE_TYPE)
    messages.declare(odom_topic, ODOM_TYPE)
    for t, image in zip(image_times, images, strict=True):
        messages.image(image_topic, t, camera_frame, encode_image(image))
    for t, pose, twist in zip(pose_times, poses, _body_twist(pose_times, poses), strict=True):
        messages.odometry(odom_topic, t, (odom_frame, child_frame), pose, twist)
    times = np.concatenate([image_times, pose_times])
    if extra_topics and len(times):
        messages.extras(robot, float(times.min()), float(times.max()))

    path = Path(path)
    with Writer(path) as writer:
        connections = {
            topic: writer.add_connection(topic, msgtype, typestore=messages.store)
            for topic, msgtype in messages.topics.items()
        }
        for ns, topic, raw in sorted(messages.records, key=lambda record: record[0]):
            writer.write(connections[topic], ns, raw)
    return path
