"""The one camera model: a forward pinhole at a height above flat ground, with the presets of each
dataset's robot and the `camera` entry of meta/navigation.json. It draws trajectories onto frames for the
CoT pictures, the evaluation plots and the sample renderer.

Which camera applies (`resolve_camera`), in order: the dataset's `meta/navigation.json` `camera` entry
(what its writer recorded); else the preset named by `--camera.preset` or, by default, by the dataset's
`source`, with any `--camera.*` field replacing the preset's value; else (no preset and no `fx` +
`height_m` given) none. The presets are nominal pinhole approximations from each robot's published
camera set-up (field of view of the centre-cropped 4:3 frame, mount height), not calibrations; fisheye
lenses make them rough towards the image edges.
"""

import logging
import math
from dataclasses import dataclass, fields, replace

import numpy as np

from .dataset_contract import CAMERA_FIELDS

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class CameraModel:
    """A pinhole camera looking straight ahead along x from `height_m` above flat ground."""

    fx: float
    fy: float
    cx: float
    cy: float
    height_m: float

    def scaled(self, factor: float) -> "CameraModel":
        return CameraModel(
            self.fx * factor, self.fy * factor, self.cx * factor, self.cy * factor, self.height_m
        )

    def project(self, points: np.ndarray) -> np.ndarray:
        """Ground points (N, 2) in the robot frame (all with x > 0) -> pixel (u, v)."""
        x, y = points[:, 0], points[:, 1]
        return np.stack([self.cx - self.fx * y / x, self.cy + self.fy * self.height_m / x], axis=-1)

    def project_ahead(self, points: np.ndarray, near_m: float) -> np.ndarray:
        """Pixels of the ground points more than `near_m` ahead (nearer ones fall below the frame)."""
        return self.project(points[points[:, 0] > near_m])

    @classmethod
    def from_navigation(cls, navigation: dict | None) -> "CameraModel | None":
        """The camera a dataset records in meta/navigation.json (`camera`), or None if it records none."""
        recorded = (navigation or {}).get("camera") or {}
        if any(recorded.get(k) is None for k in CAMERA_FIELDS):
            return None
        return cls(*(float(recorded[k]) for k in CAMERA_FIELDS))

    def to_navigation(self) -> dict[str, float]:
        """The `camera` entry of meta/navigation.json."""
        return {k: float(getattr(self, k)) for k in CAMERA_FIELDS}


@dataclass(frozen=True)
class CameraPreset:
    # Horizontal field of view of the stored (centre-cropped 4:3) frame, degrees.
    hfov_deg: float
    # Camera height above the ground, metres.
    height_m: float

    def at(self, width: int, height: int) -> CameraModel:
        focal = (width / 2) / math.tan(math.radians(self.hfov_deg) / 2)
        return CameraModel(focal, focal, width / 2, height / 2, self.height_m)


# SCAND: mostly Spot's front camera (1280x720, ~90 deg wide; ~74 deg after the 4:3 crop), ~0.9 m up.
SCAND_CAMERA = CameraPreset(hfov_deg=74.0, height_m=0.9)
# RECON: a Jackal's left wide-angle camera (640x480), ~0.45 m up.
RECON_CAMERA = CameraPreset(hfov_deg=100.0, height_m=0.45)
# GoStanford: a TurtleBot2's fisheye front camera, ~0.35 m up.
GOSTANFORD_CAMERA = CameraPreset(hfov_deg=120.0, height_m=0.35)
CAMERA_PRESETS = {"scand": SCAND_CAMERA, "recon": RECON_CAMERA, "gostanford": GOSTANFORD_CAMERA}


@dataclass
class CameraConfig:
    # Preset (scand, recon, gostanford); unset = the dataset's `source` in meta/navigation.json.
    preset: str | None = None
    # Focal lengths and principal point in pixels of the stored frames; each replaces the preset's.
    fx: float | None = None
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    # Camera height above the ground, metres.
    height_m: float | None = None


def resolve_camera(
    config: CameraConfig, navigation: dict | None, width: int, height: int
) -> CameraModel | None:
    """The camera for the overlay (module docstring for the order), or None for top-down only."""
    navigation = navigation or {}
    overrides = {f.name: getattr(config, f.name) for f in fields(config) if f.name != "preset"}
    overrides = {k: v for k, v in overrides.items() if v is not None}
    recorded = CameraModel.from_navigation(navigation)
    if recorded is not None:
        if overrides:
            logger.warning(
                "The dataset records its camera in meta/navigation.json; ignoring --camera.* values."
            )
        return recorded
    name = config.preset or navigation.get("source")
    if config.preset is not None and config.preset not in CAMERA_PRESETS:
        raise ValueError(f"--camera.preset must be one of {sorted(CAMERA_PRESETS)}, got {config.preset!r}.")
    preset = CAMERA_PRESETS.get(str(name).lower()) if name else None
    if preset is not None:
        return replace(preset.at(width, height), **overrides)
    if "fx" in overrides and "height_m" in overrides:
        base = CameraModel(overrides["fx"], overrides["fx"], width / 2, height / 2, overrides["height_m"])
        return replace(base, **overrides)
    return None
