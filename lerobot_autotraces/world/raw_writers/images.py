"""JPEG encoding shared by the raw-format writers."""

import cv2
import numpy as np


def encode_image(image: np.ndarray | bytes, quality: int = 95) -> bytes:
    """JPEG bytes of an RGB uint8 image; bytes pass through unchanged, so callers can plant broken frames."""
    if isinstance(image, bytes):
        return image
    ok, buf = cv2.imencode(
        ".jpg",
        cv2.cvtColor(np.asarray(image, np.uint8), cv2.COLOR_RGB2BGR),
        [cv2.IMWRITE_JPEG_QUALITY, quality],
    )
    if not ok:
        raise ValueError(f"cannot JPEG-encode an image of shape {np.shape(image)}")
    return buf.tobytes()
