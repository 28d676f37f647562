"""The trajectory pictures of the CoT prompt (paper Fig. 3): history red, ground-truth future blue,
meta-action letters along the future.

A top-down sketch is always drawn; the same is drawn onto the current camera frame when the camera's
intrinsics and height above the ground are known (`lerobot_autotraces.camera.resolve_camera` says which
camera applies). Images are RGB arrays; `encode_image` turns them into PNG/JPEG bytes.
"""

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..camera import CameraModel
from .meta_actions import MetaActionConfig, label_positions

HISTORY_RGB = (220, 30, 30)
FUTURE_RGB = (30, 70, 230)
GOAL_RGB = (20, 150, 40)
LETTER_RGB = (10, 10, 10)


@dataclass
class DrawConfig:
    # Side of the square top-down sketch, pixels.
    sketch_px: int = 384
    # Smallest extent the sketch shows, metres (short paths are not blown up).
    sketch_min_extent_m: float = 6.0
    # Upscaling of the camera frame before drawing, so letters stay legible on 160x120 frames.
    overlay_scale: int = 3
    # Nearest ground distance drawn on the camera frame, metres.
    near_m: float = 0.3


def _put_letter(image: np.ndarray, text: str, at: tuple[float, float], scale: float) -> None:
    (w, h), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 2)
    org = (int(at[0] - w / 2), int(at[1] + h / 2))
    cv2.putText(image, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 4, cv2.LINE_AA)
    cv2.putText(image, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, LETTER_RGB, 2, cv2.LINE_AA)


def _polyline(image: np.ndarray, pixels: np.ndarray, colour: tuple[int, int, int], thickness: int) -> None:
    if len(pixels) >= 2:
        cv2.polylines(image, [np.round(pixels).astype(np.int32)], False, colour, thickness, cv2.LINE_AA)
    for p in np.round(pixels).astype(np.int32):
        cv2.circle(image, (int(p[0]), int(p[1])), thickness + 1, colour, -1, cv2.LINE_AA)


def draw_top_down(
    history: np.ndarray,
    future: np.ndarray,
    goal: np.ndarray,
    labels: list[str],
    meta: MetaActionConfig,
    draw: DrawConfig,
) -> np.ndarray:
    """(S, S, 3) sketch: robot at the centre-bottom area facing up (x up, y left), 1 m grid."""
    size = draw.sketch_px
    points = np.concatenate([np.zeros((1, 2)), history, future, goal[None]])
    low, high = points.min(0), points.max(0)
    extent = max(float((high - low).max()), draw.sketch_min_extent_m)
    centre = (low + high) / 2
    scale = (size * 0.84) / extent

    def to_px(p: np.ndarray) -> np.ndarray:
        p = np.atleast_2d(p)
        return np.stack(
            [size / 2 - (p[:, 1] - centre[1]) * scale, size / 2 - (p[:, 0] - centre[0]) * scale], 1
        )

    image = np.full((size, size, 3), 255, dtype=np.uint8)
    for metre in np.arange(math.floor(centre[0] - extent), math.ceil(centre[0] + extent) + 1):
        row = int(to_px(np.array([metre, centre[1]]))[0, 1])
        cv2.line(image, (0, row), (size, row), (225, 225, 225), 1)
    for metre in np.arange(math.floor(centre[1] - extent), math.ceil(centre[1] + extent) + 1):
        col = int(to_px(np.array([centre[0], metre]))[0, 0])
        cv2.line(image, (col, 0), (col, size), (225, 225, 225), 1)
    origin = np.zeros((1, 2))
    _polyline(image, to_px(np.concatenate([history, origin])), HISTORY_RGB, 2)
    _polyline(image, to_px(np.concatenate([origin, future])), FUTURE_RGB, 2)
    gx, gy = to_px(goal)[0]
    cv2.drawMarker(image, (int(gx), int(gy)), GOAL_RGB, cv2.MARKER_STAR, 18, 2)
    ox, oy = to_px(origin)[0]
    robot = np.array([[ox, oy - 9], [ox - 6, oy + 6], [ox + 6, oy + 6]], dtype=np.int32)
    cv2.fillPoly(image, [robot], (0, 0, 0))
    if len(future):
        normal_offset = 14
        for letter, at in zip(labels, to_px(label_positions(future, meta)), strict=True):
            _put_letter(image, letter, (at[0] + normal_offset, at[1]), 0.55)
    cv2.putText(image, "grid 1 m", (6, size - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (120, 120, 120), 1)
    return image


def _clip_to_front(polyline: np.ndarray, near: float) -> list[np.ndarray]:
    """Pieces of a ground polyline with x >= near; segments crossing the near plane are cut there."""
    pieces, current = [], []
    for a, b in zip(polyline[:-1], polyline[1:], strict=True):
        a_in, b_in = a[0] >= near, b[0] >= near
        if not (a_in or b_in):
            continue
        cut = a + (b - a) * (near - a[0]) / (b[0] - a[0]) if a_in != b_in else None
        if not a_in:
            current = [cut]
        elif not current:
            current = [a]
        current.append(b if b_in else cut)
        if not b_in:
            pieces.append(np.array(current))
            current = []
    if current:
        pieces.append(np.array(current))
    return pieces


def draw_on_camera(
    frame: np.ndarray,
    history: np.ndarray,
    future: np.ndarray,
    labels: list[str],
    camera: CameraModel,
    meta: MetaActionConfig,
    draw: DrawConfig,
) -> np.ndarray:
    """The current frame, upscaled, with the trajectory drawn on the ground plane."""
    scale = draw.overlay_scale
    image = cv2.resize(frame, (frame.shape[1] * scale, frame.shape[0] * scale), interpolation=cv2.INTER_CUBIC)
    camera = camera.scaled(scale)
    origin = np.zeros((1, 2))
    for path, colour in (
        (np.concatenate([history, origin]), HISTORY_RGB),
        (np.concatenate([origin, future]), FUTURE_RGB),
    ):
        for piece in _clip_to_front(path, draw.near_m):
            _polyline(image, camera.project(piece), colour, scale)
    if len(future):
        positions = label_positions(future, meta)
        for letter, at in zip(labels, positions, strict=True):
            if at[0] >= draw.near_m:
                u, v = camera.project(at[None])[0]
                if 0 <= u < image.shape[1] and 0 <= v < image.shape[0]:
                    _put_letter(image, letter, (u + 4 * scale, v - 4 * scale), 0.3 * scale)
    return image


def encode_image(image: np.ndarray, fmt: str = "png", jpeg_quality: int = 90) -> tuple[bytes, str]:
    """RGB array -> (bytes, MIME type)."""
    bgr = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    if fmt == "png":
        ok, data = cv2.imencode(".png", bgr)
        mime = "image/png"
    elif fmt in ("jpeg", "jpg"):
        ok, data = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
        mime = "image/jpeg"
    else:
        raise ValueError(f"image format must be png or jpeg, got {fmt!r}")
    if not ok:
        raise ValueError("OpenCV could not encode the image.")
    return data.tobytes(), mime
