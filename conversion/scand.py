"""SCAND reader: one ROS1 bag of a Spot or a Jackal, read with `rosbags` (no ROS install needed)."""

import heapq
import math
import struct
from bisect import bisect_left
from collections.abc import Callable, Collection, Iterator
from contextlib import closing
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.interfaces import Connection, TopicInfo
from rosbags.rosbag1 import Reader, ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from .raw_io import decode_rgb, one_line
from .recording import Recording, RecordingError, Streams

IMAGE_TYPE = "sensor_msgs/msg/CompressedImage"
ODOM_TYPE = "nav_msgs/msg/Odometry"


@dataclass(frozen=True)
class ScandTopics:
    """The camera and odometry topics a SCAND robot records."""

    image: str
    odom: str


MAIN_TOPICS = {
    "spot": ScandTopics(image="/image_raw/compressed", odom="/odom"),
    "jackal": ScandTopics(image="/camera/rgb/image_raw/compressed", odom="/jackal_velocity_controller/odom"),
}
# Topic prefixes that only one robot's bags carry (checked in this order; Jackal's are the specific ones).
_ROBOT_MARKERS = {
    "jackal": ("/jackal_velocity_controller/", "/camera/rgb/", "/bluetooth_teleop/"),
    "spot": ("/spot/", "/image_raw/"),
}
# What damaged bytes make rosbags, its decompressors or its deserialisers raise.
_DAMAGE = (
    ReaderError,
    SerdeError,
    AssertionError,
    EOFError,
    LookupError,
    OSError,
    RuntimeError,
    ValueError,
    struct.error,
)


@cache
def _typestore() -> Typestore:
    """ROS1 Noetic message definitions, loaded once (about 0.1 s)."""
    return get_typestore(Stores.ROS1_NOETIC)


def robot_from_name(stem: str) -> str:
    """ "spot" / "jackal" when an underscore token of the name says so (`A_Spot_AHG_...`), else "unknown"."""
    tokens = {token.lower() for token in stem.split("_")}
    return next((robot for robot in MAIN_TOPICS if robot in tokens), "unknown")


def robot_from_topics(topics: Collection[str]) -> str:
    """The robot whose characteristic topics the bag carries, else "unknown"."""
    for robot, prefixes in _ROBOT_MARKERS.items():
        if any(topic.startswith(prefixes) for topic in topics):
            return robot
    return "unknown"


def image_topic_rank(topic: str) -> int | None:
    """0: a SCAND main camera; 1: a front camera; 2: the left eye of a front stereo pair; None: not usable.

    Spot's `/spot/camera/left` is a side camera, so a bare `left` counts only outside `/spot/`.
    """
    if topic in {topics.image for topics in MAIN_TOPICS.values()}:
        return 0
    parts = topic.lower().strip("/").split("/")
    if any("front" in part for part in parts):
        return 1
    if "left" in parts and parts[0] != "spot":
        return 2
    return None


def odom_topic_rank(topic: str, robot: str) -> int:
    """0: the robot's own odometry topic; 1: the other SCAND robot's; 2: any other Odometry topic."""
    if robot in MAIN_TOPICS and topic == MAIN_TOPICS[robot].odom:
        return 0
    return 1 if topic in {topics.odom for topics in MAIN_TOPICS.values()} else 2


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Heading about the vertical axis (no angle offset for either robot)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _stamp_s(header: Any, bag_ns: int) -> float:
    """Header stamp in seconds; the bag record time when the publisher left the stamp zero."""
    stamp = header.stamp
    if stamp.sec == 0 and stamp.nanosec == 0:
        return bag_ns * 1e-9
    return stamp.sec + stamp.nanosec * 1e-9


@dataclass
class ScandBag(Recording):
    """One SCAND bag; reading detects its topics (`image_topic`, `odom_topic`) and, if need be, `robot`.

    Construction only looks at the file name, so recordings can be listed and split without opening bags.
    """

    path: Path
    name: str = field(init=False)
    source: str = field(init=False, default="scand")
    robot: str = field(init=False)
    split_group: str = field(init=False)
    image_topic: str | None = field(init=False, default=None)
    odom_topic: str | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        self.path = Path(self.path)
        self.name = self.path.stem
        self.split_group = self.name
        self.robot = robot_from_name(self.name)

    def read_streams(self) -> Streams:
        with closing(self._open()) as reader:
            image_conns, odom_conns = self._select_topics(reader)
            image_ids = {conn.id for conn in image_conns}
            image_times: list[float] = []
            pose_times: list[float] = []
            poses: list[tuple[float, float, float]] = []
            garbled = 0
            for conn, bag_ns, raw in self._messages(reader, image_conns + odom_conns):
                msg = self._deserialize(raw, conn)
                if conn.id in image_ids:
                    # An undeserialisable image keeps its slot (load_images gives None for it).
                    image_times.append(bag_ns * 1e-9 if msg is None else _stamp_s(msg.header, bag_ns))
                elif msg is None:
                    garbled += 1
                else:
                    pose = msg.pose.pose
                    q = pose.orientation
                    pose_times.append(_stamp_s(msg.header, bag_ns))
                    poses.append((pose.position.x, pose.position.y, yaw_from_quaternion(q.x, q.y, q.z, q.w)))
        if not poses:
            raise self._error(f"no message on odometry topic {self.odom_topic} could be deserialised")
        dropped = [f"{self.odom_topic}: {garbled} undeserialisable message(s)"] if garbled else []
        return Streams(
            image_times=np.asarray(image_times, dtype=np.float64),
            pose_times=np.asarray(pose_times, dtype=np.float64),
            poses=np.asarray(poses, dtype=np.float64).reshape(-1, 3),
            dropped=dropped,
        )

    def load_images(self, indices: list[int]) -> list[np.ndarray | None]:
        """One pass over the image connections from the first wanted message, decoding only wanted ones."""
        if not indices:
            return []
        wanted = sorted(set(indices))
        decoded: dict[int, np.ndarray | None] = {}
        with closing(self._open()) as reader:
            image_conns, _ = self._select_topics(reader)
            # messages() yields the merged, time-sorted index of the connections: positions follow it.
            times = [entry.time for entry in heapq.merge(*(reader.indexes[conn.id] for conn in image_conns))]
            if wanted[0] < 0 or wanted[-1] >= len(times):
                raise IndexError(f"{self.path}: image index out of range 0..{len(times) - 1}")
            start = times[wanted[0]]
            position = bisect_left(times, start)
            pending = iter(wanted)
            target = next(pending)
            for conn, bag_ns, raw in self._messages(reader, image_conns, start=start):
                if bag_ns != times[position]:
                    raise RuntimeError(f"{self.path}: rosbags yielded messages out of index order")
                if position == target:
                    msg = self._deserialize(raw, conn)
                    decoded[position] = None if msg is None else decode_rgb(msg.data)
                    target = next(pending, None)
                    if target is None:
                        break
                position += 1
        return [decoded.get(i) for i in indices]

    def _error(self, reason: str) -> RecordingError:
        return RecordingError(f"{self.path}: {reason}")

    def _open(self) -> Reader:
        """An open reader; a missing, truncated or corrupt bag becomes a RecordingError naming it."""
        try:
            reader = Reader(self.path)
            reader.open()
        except _DAMAGE as err:
            raise self._error(f"cannot read bag ({one_line(err)})") from err
        return reader

    def _messages(
        self, reader: Reader, conns: list[Connection], start: int | None = None
    ) -> Iterator[tuple[Connection, int, bytes]]:
        """reader.messages(), with damaged chunk data turned into a RecordingError naming the bag."""
        messages = reader.messages(conns, start=start)
        while True:
            try:
                item = next(messages)
            except StopIteration:
                return
            except _DAMAGE as err:
                raise self._error(f"damaged message data ({one_line(err)})") from err
            yield item

    @staticmethod
    def _deserialize(raw: bytes, conn: Connection) -> Any | None:
        try:
            return _typestore().deserialize_ros1(raw, conn.msgtype)
        except _DAMAGE:
            return None

    def _select_topics(self, reader: Reader) -> tuple[list[Connection], list[Connection]]:
        """Pick the camera and odometry topics (deterministically) and record them on the recording."""
        topics = reader.topics
        if self.robot == "unknown":
            self.robot = robot_from_topics(topics)
        self.image_topic = self._pick(topics, IMAGE_TYPE, "image", image_topic_rank)
        self.odom_topic = self._pick(topics, ODOM_TYPE, "odometry", lambda t: odom_topic_rank(t, self.robot))
        return topics[self.image_topic].connections, topics[self.odom_topic].connections

    def _pick(
        self, topics: dict[str, TopicInfo], msgtype: str, what: str, rank: Callable[[str], int | None]
    ) -> str:
        """The best-ranked usable topic with messages; RecordingError when none is usable or all are empty."""
        of_type = sorted(topic for topic, info in topics.items() if info.msgtype == msgtype)
        usable = sorted((t for t in of_type if rank(t) is not None), key=lambda t: (rank(t), t))
        if not usable:
            found = ", ".join(of_type) or "none"
            raise self._error(f"no usable {what} topic ({msgtype.rsplit('/', 1)[-1]} topics: {found})")
        with_messages = [topic for topic in usable if topics[topic].msgcount > 0]
        if not with_messages:
            raise self._error(f"{what} topic {usable[0]} has no messages")
        return with_messages[0]
