"""Helpers the raw-format readers share: decoding stored image bytes, one-line error reasons."""

import cv2
import numpy as np


def decode_rgb(data: bytes | np.ndarray) -> np.ndarray | None:
    """RGB uint8 (H, W, 3) from JPEG / PNG bytes, or None when they do not decode (the converter drops it)."""
    buf = np.frombuffer(data, dtype=np.uint8) if isinstance(data, bytes) else np.asarray(data, dtype=np.uint8)
    if buf.size == 0:
        return None
    try:
        bgr = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    except cv2.error:
        return None
    return None if bgr is None else cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def one_line(err: BaseException) -> str:
    """An exception as one line (RecordingError messages must be single lines)."""
    text = " ".join(str(err).split())
    return f"{type(err).__name__}: {text}" if text else type(err).__name__
