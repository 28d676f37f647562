"""The configurations of the world's commands, a leaf: `autotraces-world` (`WorldConfig`, with the raw
formats it writes), `autotraces-takeover` (`TakeoverConfig`) and `autotraces-sample-data`
(`SampleDataConfig`), imported by their runners (export.py, takeover_recordings.py, sample_data.py) and
by the suites, never importing them."""

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from ..utils.setting_ranges import Range, check_fields, parse_image_size
from .recovery import RecoverySettings
from .render import Camera
from .scenes import FAMILIES
from .simulate import SimulationSettings


@dataclass(frozen=True)
class FormatSpec:
    """What a raw format's files look like."""

    # Camera frames per second (RECON and GNM store no clock: their readers assume 4 Hz by default).
    camera_fps: float
    # Native image (width, height).
    image_size: tuple[int, int]
    # Horizontal field of view (degrees).
    hfov_deg: float


FORMATS = {
    "scand": FormatSpec(camera_fps=10.0, image_size=(1280, 720), hfov_deg=90.0),
    "recon": FormatSpec(camera_fps=4.0, image_size=(640, 480), hfov_deg=100.0),
    "gnm": FormatSpec(camera_fps=4.0, image_size=(160, 120), hfov_deg=90.0),
}


# Camera height above the floor by robot (m).
MOUNT_HEIGHT_M = {"spot": 0.75, "jackal": 0.5}


def format_camera(raw_format: str, robot: str, size: tuple[int, int] | None = None) -> Camera:
    """The camera a raw format's frames are rendered with: its native size (or `size`), its field of view,
    and the robot's mount height (the closed-loop environment renders with the same one)."""
    spec = FORMATS[raw_format]
    return Camera(*(size or spec.image_size), hfov_deg=spec.hfov_deg, mount_height_m=MOUNT_HEIGHT_M[robot])


# A named alias, which draccus's help reads (it skips annotations with quotes in them).
Format = Literal["scand", "recon", "gnm"]


class WorldError(Exception):
    """Unusable options or output folder; the message says which."""


# The range of each option that sizes the recordings, their writing time or the workers.
WORLD_RANGES: dict[str, Range] = {
    "episodes": Range(1, 100_000, whole=True),
    "seed": Range(0, 2**63 - 1, whole=True),
    "workers": Range(1, 256, whole=True),
    "camera_fps": Range(0.0, 20.0, low_open=True, optional=True),
    "max_duration_s": Range(0.0, 3600.0, low_open=True),
    "jpeg_quality": Range(1, 100, whole=True),
}


def _parse_size(text: str) -> tuple[int, int]:
    return parse_image_size(text, example="640x480", error=WorldError)


@dataclass
class WorldConfig:
    # Folder for the recordings and world_manifest.json (created; must be empty unless --overwrite).
    output_dir: Path
    # Raw format: scand (ROS1 bags), recon (HDF5 files) or gnm (GNM processed trajectory folders).
    format: Format = "scand"
    # Number of episodes, one file (or GNM folder) each.
    episodes: int = 8
    # Comma-separated scene families, taken in turn: corridor, plaza, office, street.
    families: str = "corridor,plaza,office,street"
    # Corpus seed; episode k's scene and run are drawn from (seed, k).
    seed: int = 0
    # Worker processes, each writing one episode at a time.
    workers: int = 1
    # Camera frame rate (Hz; a divisor of the 20 Hz odometry); default: 10 for bags, 4 for RECON and GNM.
    camera_fps: float | None = None
    # Image WIDTHxHEIGHT; default: the format's native size (1280x720, 640x480, 160x120).
    image_size: str | None = None
    # An episode ends at its last goal or after this long (s).
    max_duration_s: float = 120.0
    # JPEG quality of the frames.
    jpeg_quality: int = 90
    # GNM only: also write GoStanford's mirrored twins `<family>F_<k>` (flipped images, y and yaw negated).
    twins: bool = False
    # Replace an earlier world in output_dir (only a folder this tool wrote, finished or not).
    overwrite: bool = False
    # Recovery data: perturbed starts and pushes on the executed turn rate that the planner corrects.
    recovery: RecoverySettings = field(default_factory=RecoverySettings)

    def __post_init__(self) -> None:
        self.output_dir = Path(self.output_dir)
        unknown = sorted(set(self.family_list) - set(FAMILIES))
        if unknown or not self.family_list:
            raise WorldError(f"--families: unknown {unknown or 'none given'}; known: {', '.join(FAMILIES)}")
        if self.format not in FORMATS:
            raise WorldError(f"--format must be one of {', '.join(FORMATS)}, not {self.format!r}")
        check_fields(self, WORLD_RANGES, prefix="--", error=WorldError)
        if self.twins and self.format != "gnm":
            raise WorldError("--twins applies to --format=gnm only")
        dt = self.simulation().dt_s
        stride = 1.0 / (self.fps * dt) if self.fps > 0 else 0.5
        if abs(stride - round(stride)) > 1e-6:
            raise WorldError(f"--camera_fps={self.fps:g} must divide the odometry rate {1 / dt:g} Hz")
        if self.image_size is not None:
            _parse_size(self.image_size)

    @property
    def family_list(self) -> list[str]:
        return [name.strip() for name in self.families.split(",") if name.strip()]

    @property
    def fps(self) -> float:
        return self.camera_fps or FORMATS[self.format].camera_fps

    @property
    def size(self) -> tuple[int, int]:
        return FORMATS[self.format].image_size if self.image_size is None else _parse_size(self.image_size)

    def simulation(self) -> SimulationSettings:
        return SimulationSettings(max_duration_s=self.max_duration_s, recovery=self.recovery)


def recording_robot(cfg: WorldConfig, index: int) -> str:
    """SCAND alternates Spot and Jackal bags; RECON is a Jackal; GNM is seen from a Jackal's height."""
    return ("spot" if index % 2 == 0 else "jackal") if cfg.format == "scand" else "jackal"


TAKEOVER_RANGES: dict[str, Range] = {
    "takeover_min_s": Range(0.0, 3600.0),
    "takeover_max_s": Range(0.0, 3600.0),
    "backoff_s": Range(0.0, 600.0),
    "takeover_every_s": Range(0.0, 3600.0),
    "lead_in_s": Range(0.0, 600.0),
    "history_length": Range(1, 64, whole=True),
}


@dataclass
class TakeoverConfig(WorldConfig):
    # Who drives until the expert takes over: straight_to_goal, constant_velocity, a ceiling folder
    # (autotraces-ceiling) or a LeRobot checkpoint (a folder or a Hub id).
    driver: str = "straight_to_goal"
    # The takeover comes at a time drawn uniformly from [takeover_min_s, takeover_max_s] (s) ...
    takeover_min_s: float = 2.0
    takeover_max_s: float = 20.0
    # ... or this long before the driver's drive ended (a contact, the goal), if that is earlier (s).
    backoff_s: float = 2.0
    # Many takeovers per drive (0 = one): the driver drives on to takeover_max_s or its end and the expert
    # takes over every this many seconds from takeover_min_s and backoff_s before the end, one recording
    # each (`<file>_<k>`), each --max_duration_s long: a label on every state the driver visits (DAgger).
    takeover_every_s: float = 0.0
    # The driver's last seconds before the takeover go into a SCAND bag's odometry ahead of the first
    # image, which the converter reads as the first frames' history (at least history_length / fps).
    lead_in_s: float = 10.0
    # Past waypoints in the driver's state: its training data's history length.
    history_length: int = 8
    # Torch device of a checkpoint driver.
    device: str = "cpu"
    # Let a checkpoint driver run code from its Hub repository (off: only code installed here runs).
    trust_remote_code: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        check_fields(self, TAKEOVER_RANGES, prefix="--", error=WorldError)
        if self.recovery.start_offset_m or self.recovery.start_yaw_deg:
            raise WorldError(
                "--recovery.start_offset_m and --recovery.start_yaw_deg do not apply: each recording starts "
                "at the driver's takeover state (--recovery.push_* still do)"
            )
        if self.takeover_min_s > self.takeover_max_s:
            raise WorldError(
                f"--takeover_min_s={self.takeover_min_s:g} is after --takeover_max_s={self.takeover_max_s:g}"
            )


# The range of each option that sizes the dataset.
SAMPLE_DATA_RANGES: dict[str, Range] = {
    "episodes": Range(1, 100_000, whole=True),
    "frames": Range(1, 100_000, whole=True),
    "fps": Range(1, 1000, whole=True),
    "history_length": Range(1, 64, whole=True),
    "goal_horizon_s": Range(0, 3600),
    "seed": Range(0, 2**63 - 1, whole=True),
}


@dataclass
class SampleDataConfig:
    # Folder to create (must not exist).
    output_dir: Path
    # Repository id stored in the dataset.
    repo_id: str = "local/autotraces_sample"
    # Number of episodes.
    episodes: int = 8
    # Frames per episode (one per second at fps 1); each drives one more pose, which ends the last motion.
    frames: int = 40
    # Frames per second (one waypoint per frame).
    fps: int = 1
    # Past waypoints in observation.state.
    history_length: int = 8
    # Goal this many seconds ahead, clamped to the episode end (a destination, not a prediction target).
    goal_horizon_s: float = 30.0
    # Random seed.
    seed: int = 0
    # Store frames as video (true) or images.
    use_videos: bool = True

    def __post_init__(self) -> None:
        """Refuse, naming the option and its range, a value no dataset can be written with."""
        check_fields(self, SAMPLE_DATA_RANGES, prefix="--")
