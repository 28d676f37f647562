"""Trajectory pictures: top-down sketch, camera overlay, which camera applies, image encoding."""

import cv2
import numpy as np
import pytest

from lerobot_autotraces.camera import SCAND_CAMERA, CameraConfig, CameraModel, resolve_camera
from lerobot_autotraces.cot.meta_actions import MetaActionConfig, label_positions, meta_actions
from lerobot_autotraces.cot.visual_prompt import (
    FUTURE_RGB,
    HISTORY_RGB,
    DrawConfig,
    draw_on_camera,
    draw_top_down,
    encode_image,
)

HISTORY = np.stack([np.linspace(-4, -0.5, 8), np.zeros(8)], axis=1)
# A left arc of radius 4 m, 6 m long.
_S = np.linspace(0.6, 6.0, 10)
LEFT_FUTURE = np.stack([4 * np.sin(_S / 4), 4 * (1 - np.cos(_S / 4))], axis=1)
STRAIGHT_FUTURE = np.stack([np.linspace(1, 8, 8), np.zeros(8)], axis=1)


def _mask(image: np.ndarray, colour: tuple[int, int, int], tolerance: int = 40) -> np.ndarray:
    return np.abs(image.astype(int) - colour).max(axis=-1) < tolerance


def test_label_positions_lie_on_the_path_one_per_label():
    labels = meta_actions(STRAIGHT_FUTURE)
    positions = label_positions(STRAIGHT_FUTURE)
    assert len(positions) == len(labels) == 8
    assert np.allclose(positions[:, 1], 0) and np.all(np.diff(positions[:, 0]) > 0)


def test_top_down_sketch_history_below_future_above_left_turn_on_the_left():
    labels = meta_actions(LEFT_FUTURE)
    assert "L" in labels
    image = draw_top_down(HISTORY, LEFT_FUTURE, LEFT_FUTURE[-1], labels, MetaActionConfig(), DrawConfig())
    assert image.shape == (384, 384, 3)
    red_rows, red_cols = np.nonzero(_mask(image, HISTORY_RGB))
    blue_rows, blue_cols = np.nonzero(_mask(image, FUTURE_RGB))
    assert len(red_rows) > 50 and len(blue_rows) > 50
    # x (forward) points up: the past lies below the future; y (left) points left.
    assert red_rows.mean() > blue_rows.mean()
    assert blue_cols.min() < red_cols.mean() - 30
    data, mime = encode_image(image, "png")
    assert mime == "image/png"
    decoded = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    assert decoded.shape == image.shape


def test_camera_projection_of_a_ground_point():
    camera = CameraModel(fx=80, fy=80, cx=80, cy=60, height_m=0.5)
    u, v = camera.project(np.array([[2.0, 0.0], [2.0, 1.0]])).T
    assert np.allclose(u, [80, 40]) and np.allclose(v, [80, 80])


def test_overlay_draws_the_future_on_the_ground_and_not_the_past_behind_the_camera():
    frame = np.full((120, 160, 3), 128, dtype=np.uint8)
    camera = CameraModel(fx=80, fy=80, cx=80, cy=60, height_m=0.5)
    labels = meta_actions(STRAIGHT_FUTURE)
    image = draw_on_camera(frame, HISTORY, STRAIGHT_FUTURE, labels, camera, MetaActionConfig(), DrawConfig())
    assert image.shape == (360, 480, 3)
    blue = _mask(image, FUTURE_RGB)
    u, v = (camera.scaled(3).project(np.array([[2.0, 0.0]]))[0]).round().astype(int)
    assert blue[v - 2 : v + 3, u - 2 : u + 3].any()
    assert not blue[: int(3 * 60) - 1].any()  # nothing above the horizon
    assert not _mask(image, HISTORY_RGB).any()  # the past lies behind the camera


def test_the_datasets_camera_wins_then_presets_then_none():
    recorded = {
        "source": "scand",
        "camera": {"fx": 80.0, "fy": 81.0, "cx": 80.0, "cy": 60.0, "height_m": 0.5},
    }
    assert resolve_camera(CameraConfig(height_m=2.0), recorded, 160, 120) == CameraModel(80, 81, 80, 60, 0.5)

    preset = resolve_camera(CameraConfig(), {"source": "scand"}, 160, 120)
    assert preset == SCAND_CAMERA.at(160, 120)
    assert preset.fx == pytest.approx(80 / np.tan(np.radians(SCAND_CAMERA.hfov_deg / 2)))
    overridden = resolve_camera(CameraConfig(preset="recon", height_m=0.6), {"source": "scand"}, 160, 120)
    assert overridden.height_m == 0.6 and overridden.fx != preset.fx

    assert resolve_camera(CameraConfig(), {"source": "gnm"}, 160, 120) is None
    assert resolve_camera(CameraConfig(fx=90, height_m=0.4), None, 160, 120) == CameraModel(
        90, 90, 80, 60, 0.4
    )
    with pytest.raises(ValueError, match="preset"):
        resolve_camera(CameraConfig(preset="nope"), None, 160, 120)
