"""`autotraces-world`: a corpus of simulated episodes written as genuine raw recordings, one file per episode.

    autotraces-world --output_dir=raw/scand --format=scand --episodes=200 --families=corridor,plaza \
        --workers=4

SCAND-style ROS1 bags (Spot and Jackal topic sets alternating, `A_Spot_<family>_<k>.bag`), RECON-style HDF5
(`jackal_<family>_<k>.hdf5`) or GNM trajectory folders (`<family>_<k>/`, with GoStanford-style mirrored
`<family>F_<k>/` twins on request), at each format's native image size so that the converters' crop and
resize run for real. OUT/world_manifest.json names each file's scene family, seed and outcome, so callers
can hold families out. Episode k depends only on (seed, k): any worker count writes the same bytes.
"""

import json
import logging
import multiprocessing
import os
import shutil
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
from tqdm import tqdm

from lerobot_autotraces.world.raw_writers import (
    encode_image,
    write_gnm_folder,
    write_recon_hdf5,
    write_scand_bag,
)

from ..cli import command
from ..utils.jsonl_log import write_atomic
from ..utils.setting_ranges import Range, check_fields, parse_image_size
from .recovery import RecoverySettings
from .render import Camera, Renderer
from .scenes import FAMILIES, episode_scene
from .simulate import Episode, SimulationSettings, simulate

logger = logging.getLogger(__name__)

MANIFEST = "world_manifest.json"
# Marks a folder as written by this tool (readers of the raw formats ignore it).
_MARKER = ".autotraces_world"
# Bag clocks start in SCAND's recording season; each episode gets its own hour.
_EPOCH_S = 1_636_000_000.0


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


def _name(cfg: WorldConfig, family: str, index: int, robot: str) -> str:
    if cfg.format == "scand":
        return f"A_{robot.capitalize()}_{family}_{index:05d}.bag"
    if cfg.format == "recon":
        return f"jackal_{family}_{index:05d}.hdf5"
    return f"{family}_{index:05d}"


def bag_start_s(index: int) -> float:
    """ROS time of episode `index`'s first step: bags an hour apart, as separate recordings are."""
    return _EPOCH_S + 3600.0 * index


def _frames(renderer: Renderer, episode: Episode, steps: np.ndarray, quality: int, twins: bool):
    """JPEG bytes of the camera frames at `steps`, and of their mirror images when `twins` (else empty).

    Frames are encoded as they are rendered: an episode's raw 1280x720 frames would take gigabytes.
    """
    jpegs, mirrored = [], []
    for k in steps:
        image = renderer.render(episode.robot[k], episode.pedestrians[k], episode.headings[k])
        jpegs.append(encode_image(image, quality))
        if twins:
            mirrored.append(encode_image(np.ascontiguousarray(image[:, ::-1]), quality))
    return jpegs, mirrored


def write_episode(cfg: WorldConfig, index: int) -> list[dict[str, Any]]:
    """Simulate, render and write episode `index`; returns its manifest entries (two with GNM twins)."""
    scene = episode_scene(cfg.family_list, cfg.seed, index)
    return write_recording(cfg, index, simulate(scene, cfg.simulation()))


def write_recording(
    cfg: WorldConfig,
    index: int,
    episode: Episode,
    extra: dict[str, Any] | None = None,
    lead_poses: np.ndarray | None = None,
) -> list[dict[str, Any]]:
    """Render and write `episode` as recording `index` of the corpus; returns its manifest entries (two
    with GNM twins), `extra` added to each. `lead_poses` (M, 3), one per world step before the episode's
    first, go into a SCAND bag's odometry ahead of its first image (the other formats hold one pose per
    image): the converter reads them as the first frames' history."""
    scene = episode.scene
    robot = recording_robot(cfg, index)
    camera = format_camera(cfg.format, robot, cfg.size)
    renderer = Renderer(scene, camera)
    steps = episode.steps_at(cfg.fps)
    name = _name(cfg, scene.family, index, robot)
    out = cfg.output_dir
    entry = {
        "file": name,
        "family": scene.family,
        "episode_index": index,
        "scene_seed": scene.seed,
        "robot": robot,
        "frames": len(steps),
        "camera_fps": cfg.fps,
        "camera": {
            "width": camera.width,
            "height": camera.height,
            "fx": camera.focal_px,
            "fy": camera.focal_px,
            "cx": camera.width / 2,
            "cy": camera.height / 2,
            "mount_height_m": camera.mount_height_m,
            "pitch_deg": camera.pitch_deg,
        },
        **episode.summary(),
    }
    if cfg.recovery.active:
        entry["recovery"] = asdict(cfg.recovery)
    entry.update(extra or {})
    poses = episode.robot[steps]
    jpegs, mirrored = _frames(renderer, episode, steps, cfg.jpeg_quality, cfg.twins)
    if cfg.format == "scand":
        t0 = bag_start_s(index)
        entry["odometry_fps"] = 1.0 / episode.dt_s
        lead = np.zeros((0, 3)) if lead_poses is None else np.asarray(lead_poses).reshape(-1, 3)
        lead_times = episode.dt_s * np.arange(-len(lead), 0)
        write_scand_bag(
            out / f"{name}.partial",
            robot,
            t0 + episode.times[steps],
            jpegs,
            t0 + np.concatenate([lead_times, episode.times]),
            np.concatenate([lead, episode.robot]),
        )
    elif cfg.format == "recon":
        write_recon_hdf5(out / f"{name}.partial", poses[:, :2], poses[:, 2], jpegs, fps=cfg.fps)
    else:
        write_gnm_folder(out / f"{name}.partial", poses[:, :2], poses[:, 2], jpegs)
    # Files get their real names only once complete, so a converter never reads half a file.
    os.replace(out / f"{name}.partial", out / name)
    entries = [entry]
    if cfg.twins:
        twin = f"{scene.family}F_{index:05d}"
        write_gnm_folder(out / f"{twin}.partial", poses[:, :2] * [1.0, -1.0], -poses[:, 2], mirrored)
        os.replace(out / f"{twin}.partial", out / twin)
        entries.append({**entry, "file": twin, "twin_of": name})
    return entries


def prepare_output(cfg: WorldConfig) -> None:
    """An empty output folder, marked as this tool's so that --overwrite may later delete it, even when a run
    was cut short before its manifest was written."""
    out = cfg.output_dir
    if out.exists() and not out.is_dir():
        raise WorldError(f"--output_dir={out} is a file, not a folder")
    if out.exists() and any(out.iterdir()):
        if not cfg.overwrite:
            raise WorldError(f"{out} is not empty (pass --overwrite to replace an earlier world there)")
        if not (out / _MARKER).is_file():
            raise WorldError(f"{out} was not written by autotraces-world: refusing to delete it")
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / _MARKER).write_text("Written by autotraces-world; --overwrite may delete this folder.\n")


def _init_worker() -> None:
    cv2.setNumThreads(1)  # the workers already use every core


def write_episodes(
    cfg: WorldConfig,
    write: Callable[[Any, int], list[dict[str, Any]]],
    desc: str,
    initializer: Callable[..., None] = _init_worker,
    initargs: tuple = (),
) -> list[dict[str, Any]]:
    """`write(cfg, k)` for every episode k, here or in `cfg.workers` spawned processes (each started by
    `initializer(*initargs)`); the manifest entries they return."""
    entries: list[dict[str, Any]] = []
    with tqdm(total=cfg.episodes, desc=desc, unit="episode") as bar:
        if cfg.workers == 1:
            for index in range(cfg.episodes):
                entries += write(cfg, index)
                bar.update()
        else:
            context = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(
                cfg.workers, context, initializer=initializer, initargs=initargs
            ) as pool:
                futures = [pool.submit(write, cfg, index) for index in range(cfg.episodes)]
                for future in as_completed(futures):
                    entries += future.result()
                    bar.update()
    return entries


def generate(cfg: WorldConfig) -> dict[str, Any]:
    """Write the corpus and its manifest; returns the manifest."""
    prepare_output(cfg)
    start = time.perf_counter()
    entries = write_episodes(cfg, write_episode, f"world ({cfg.format})")
    return write_manifest(cfg, entries, time.perf_counter() - start)


def write_manifest(
    cfg: WorldConfig, entries: list[dict[str, Any]], seconds: float, extra: dict[str, Any] | None = None
) -> dict[str, Any]:
    """OUT/world_manifest.json for the recordings `entries` describe (`extra` added at its top level): the
    last file written, so a folder without it is an unfinished world. Returns the manifest."""
    entries = sorted(entries, key=lambda entry: (entry["episode_index"], "twin_of" in entry))
    manifest = {
        "format": cfg.format,
        "seed": cfg.seed,
        "families": cfg.family_list,
        "episodes": cfg.episodes,
        "camera_fps": cfg.fps,
        "image_size": list(cfg.size),
        "max_duration_s": cfg.max_duration_s,
        **(extra or {}),
        "files": entries,
    }
    write_atomic(cfg.output_dir / MANIFEST, json.dumps(manifest, indent=1) + "\n")
    frames = sum(entry["frames"] for entry in entries)
    reached = sum(entry["reached_goal"] for entry in entries)
    logger.info(
        "Wrote %d %s files (%d frames, %d of %d reached their goal) to %s in %.1f s: %.2f s per episode",
        len(entries),
        cfg.format,
        frames,
        reached,
        len(entries),
        cfg.output_dir,
        seconds,
        seconds / cfg.episodes,
    )
    return manifest


@command("autotraces-world", bad_input=(WorldError,))
def main(cfg: WorldConfig) -> None:
    generate(cfg)


if __name__ == "__main__":
    main()
