"""Write trajectory folders in the GNM processed format (`0.jpg ... (N-1).jpg` + `traj_data.pkl`)."""

import pickle
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .images import encode_image


def write_gnm_folder(
    directory: Path | str,
    positions: np.ndarray,
    yaw: np.ndarray,
    images: Sequence[np.ndarray | bytes],
    *,
    object_dtype: bool = False,
    yaw_column: bool = False,
    protocol: int = pickle.DEFAULT_PROTOCOL,
) -> Path:
    """Write one GNM trajectory folder (created if needed) and return it.

    `positions` (N, 2), `yaw` (N,), `images` RGB uint8 (JPEG-encoded here) or bytes written as they are.
    `object_dtype` and `yaw_column` reproduce the variants found in published files: dtype=object arrays
    and yaw of shape (N, 1); `protocol` picks the pickle protocol.
    """
    positions = np.asarray(positions, dtype=np.float64)
    yaw = np.asarray(yaw, dtype=np.float64).reshape(-1)
    if positions.ndim != 2 or positions.shape[1] != 2 or not len(positions) == len(yaw) == len(images):
        raise ValueError("need positions (N, 2), yaw (N,) and N images")
    if yaw_column:
        yaw = yaw[:, None]
    if object_dtype:
        positions, yaw = positions.astype(object), yaw.astype(object)

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    for i, image in enumerate(images):
        (directory / f"{i}.jpg").write_bytes(encode_image(image))
    with open(directory / "traj_data.pkl", "wb") as f:
        pickle.dump({"position": positions, "yaw": yaw}, f, protocol=protocol)
    return directory
