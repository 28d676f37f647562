"""Write HDF5 files laid out like RECON trajectories (NUL-padded JPEG byte strings, Jackal odometry)."""

from collections.abc import Sequence
from pathlib import Path

import h5py
import numpy as np

from .images import encode_image


def write_recon_hdf5(
    path: Path | str,
    positions: np.ndarray,
    yaw: np.ndarray,
    images: Sequence[np.ndarray | bytes],
    *,
    extra_keys: bool = True,
    fps: float = 4.0,
) -> Path:
    """Write one RECON-style trajectory file and return its path.

    `positions` (T, 3) or (T, 2) (z is then zero), `yaw` (T,), `images` RGB uint8 (JPEG-encoded here) or
    bytes stored as they are. `images/rgb_left` holds fixed-length `S` strings, so shorter JPEGs are
    NUL-padded as in the real files. With `extra_keys`, a few of the other keys are written too
    (right camera, measured and commanded velocities at `fps`), so readers must pick theirs.
    """
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] not in (2, 3):
        raise ValueError(f"positions must be (T, 3) or (T, 2), not {positions.shape}")
    if positions.shape[1] == 2:
        positions = np.column_stack([positions, np.zeros(len(positions))])
    yaw = np.asarray(yaw, dtype=np.float64).reshape(-1)
    if not len(positions) == len(yaw) == len(images):
        raise ValueError("positions, yaw and images must have the same length")
    jpegs = np.array([encode_image(image) for image in images], dtype=np.bytes_)

    path = Path(path)
    with h5py.File(path, "w") as f:
        f["jackal/position"] = positions
        f["jackal/yaw"] = yaw
        f["images/rgb_left"] = jpegs
        if extra_keys:
            f["images/rgb_right"] = jpegs
            dt = 1.0 / fps
            speed = np.linalg.norm(np.diff(positions[:, :2], axis=0, prepend=positions[:1, :2]), axis=1) / dt
            turn = np.diff(np.unwrap(yaw), prepend=yaw[:1]) / dt
            for group in ("jackal", "commands"):
                f[f"{group}/linear_velocity"] = speed
                f[f"{group}/angular_velocity"] = turn
    return path
