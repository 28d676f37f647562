"""RECON reader: one Jackal trajectory HDF5 file (odometry + NUL-padded JPEG strings, no clock)."""

import math
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from .raw_io import decode_rgb, one_line
from .recording import Recording, RecordingError, Streams

POSITION_KEY = "jackal/position"
YAW_KEY = "jackal/yaw"
IMAGE_KEY = "images/rgb_left"
# What h5py raises on damaged files, missing keys or data of the wrong kind.
_DAMAGE = (OSError, KeyError, ValueError, TypeError, RuntimeError)


@dataclass
class ReconFile(Recording):
    """One RECON file. Frames are evenly spaced at `native_fps` (the files store no timestamps)."""

    path: Path
    native_fps: float
    name: str = field(init=False)
    source: str = field(init=False, default="recon")
    robot: str = field(init=False, default="jackal")
    split_group: str = field(init=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.native_fps) and self.native_fps > 0):
            raise ValueError(f"native_fps must be positive, not {self.native_fps}")
        self.path = Path(self.path)
        self.name = self.path.stem
        self.split_group = self.name

    def read_streams(self) -> Streams:
        with self._open() as f:
            position = self._read(f, POSITION_KEY)
            yaw = self._read(f, YAW_KEY)
            images = self._dataset(f, IMAGE_KEY)
            if position.ndim != 2 or position.shape[1] < 2:
                raise self._error(POSITION_KEY, f"has shape {position.shape}, expected (T, 3)")
            if yaw.ndim == 2 and yaw.shape[1] == 1:
                yaw = yaw[:, 0]
            count = len(position)
            if count == 0:
                raise self._error(POSITION_KEY, "is empty")
            if yaw.shape != (count,):
                raise self._error(YAW_KEY, f"has shape {yaw.shape} but {POSITION_KEY} has {count} rows")
            if images.ndim != 1 or images.dtype.kind not in "SO":
                raise self._error(IMAGE_KEY, f"holds {images.dtype} {images.shape}, not (T,) byte strings")
            if len(images) != count:
                raise self._error(IMAGE_KEY, f"has {len(images)} images but {POSITION_KEY} has {count} rows")
        times = np.arange(count, dtype=np.float64) / self.native_fps
        poses = np.column_stack([position[:, :2], yaw])
        return Streams(image_times=times, pose_times=times.copy(), poses=poses)

    def load_images(self, indices: list[int]) -> list[np.ndarray | None]:
        """Reads only the wanted strings; NUL padding is stripped, an unreadable entry gives None."""
        decoded: dict[int, np.ndarray | None] = {}
        with self._open() as f:
            images = self._dataset(f, IMAGE_KEY)
            if any(not 0 <= i < len(images) for i in indices):
                raise IndexError(f"{self.path}: image index out of range 0..{len(images) - 1}")
            for i in sorted(set(indices)):
                try:
                    item = images[i]
                except _DAMAGE:
                    decoded[i] = None
                    continue
                data = item.tobytes() if isinstance(item, np.ndarray) else bytes(item)
                decoded[i] = decode_rgb(data.rstrip(b"\0"))
        return [decoded[i] for i in indices]

    def _error(self, key: str, reason: str) -> RecordingError:
        return RecordingError(f"{self.path}: {key} {reason}")

    def _open(self) -> h5py.File:
        try:
            return h5py.File(self.path, "r")
        except _DAMAGE as err:
            raise RecordingError(f"{self.path}: cannot open HDF5 file ({one_line(err)})") from err

    def _dataset(self, f: h5py.File, key: str) -> h5py.Dataset:
        try:
            dataset = f[key]
        except _DAMAGE as err:
            raise self._error(key, f"is missing or unreadable ({one_line(err)})") from err
        if not isinstance(dataset, h5py.Dataset):
            raise self._error(key, "is a group, expected a dataset")
        return dataset

    def _read(self, f: h5py.File, key: str) -> np.ndarray:
        """A whole numeric dataset as float64."""
        dataset = self._dataset(f, key)
        try:
            return np.asarray(dataset[()], dtype=np.float64)
        except _DAMAGE as err:
            raise self._error(key, f"cannot be read as numbers ({one_line(err)})") from err
