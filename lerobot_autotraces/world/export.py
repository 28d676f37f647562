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
from dataclasses import asdict
from typing import Any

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
from .configuration_world import WorldConfig, WorldError, format_camera, recording_robot
from .render import Renderer
from .scenes import episode_scene
from .simulate import Episode, simulate

logger = logging.getLogger(__name__)

MANIFEST = "world_manifest.json"
# Marks a folder as written by this tool (readers of the raw formats ignore it).
_MARKER = ".autotraces_world"
# Bag clocks start in SCAND's recording season; each episode gets its own hour.
_EPOCH_S = 1_636_000_000.0


def _name(cfg: WorldConfig, family: str, index: int, robot: str, part: int | None) -> str:
    number = f"{index:05d}" if part is None else f"{index:05d}_{part:03d}"
    if cfg.format == "scand":
        return f"A_{robot.capitalize()}_{family}_{number}.bag"
    if cfg.format == "recon":
        return f"jackal_{family}_{number}.hdf5"
    return f"{family}_{number}"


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
    part: int | None = None,
) -> list[dict[str, Any]]:
    """Render and write `episode` as recording `index` of the corpus (its `part`-th, where one episode
    index gives several); returns its manifest entries (two with GNM twins), `extra` added to each.
    `lead_poses` (M, 3), one per world step before the episode's first, go into a SCAND bag's odometry
    ahead of its first image (the other formats hold one pose per image): the converter reads them as the
    first frames' history."""
    scene = episode.scene
    robot = recording_robot(cfg, index)
    camera = format_camera(cfg.format, robot, cfg.size)
    renderer = Renderer(scene, camera)
    steps = episode.steps_at(cfg.fps)
    name = _name(cfg, scene.family, index, robot, part)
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
        twin = _name(cfg, f"{scene.family}F", index, robot, part)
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
