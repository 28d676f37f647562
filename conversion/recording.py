"""What every raw-format reader hands the converter: one recording as time-stamped streams."""

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np


class RecordingError(Exception):
    """A source file cannot be converted; the message names the file and the reason (one line)."""


@dataclass
class Streams:
    """Timestamps of the camera frames and the odometry of one recording, in seconds.

    Readers return them as stored (possibly unsorted, duplicated or with NaN); the converter
    validates, sorts, pairs and resamples them and reports what it dropped.
    """

    image_times: np.ndarray  # (N,) float64 seconds
    pose_times: np.ndarray  # (M,) float64 seconds
    poses: np.ndarray  # (M, 3) float64: x, y (metres, odometry frame), yaw (radians)
    # Spans or messages the reader itself had to leave out, each "what: why" (go into the report).
    dropped: list[str] = field(default_factory=list)


class Recording(ABC):
    """One source recording: a SCAND bag, a RECON HDF5 file or a GNM trajectory folder."""

    # Unit of the train/test split and of the report: bag / HDF5 stem, or GNM trajectory name.
    name: str
    # Dataset family: "scand", "recon", "gostanford" or "gnm".
    source: str
    # Robot: "spot", "jackal", ... ("unknown" when the files do not say).
    robot: str
    # Recordings with the same group always land in the same split (GoStanford `x` and `xF` twins).
    split_group: str

    @abstractmethod
    def read_streams(self) -> Streams:
        """Read timestamps and odometry (cheap: no image is decoded). Raises RecordingError."""

    @abstractmethod
    def load_images(self, indices: list[int]) -> list[np.ndarray | None]:
        """RGB uint8 (H, W, 3) images at positions `indices` of `Streams.image_times`, native resolution.

        An image that cannot be decoded comes back as None (the converter drops that frame, splits
        the segment there and reports it); an unreadable file raises RecordingError.
        """
