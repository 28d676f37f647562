"""Conversion throughput on a generated SCAND-style corpus (Spot and Jackal ROS1 bags, real message types).

    python benchmarks/convert_throughput.py --bags=20 --seconds=60 --workers=2

Bags are written once into work_dir/raw (1280x720 JPEG camera, 50 Hz odometry, both robots' topics)
and reused by later runs; each run converts them with `autotraces-convert` and prints the report's
frames per second (output frames at --fps, i.e. one per second of recording by default).
"""

import json
import os
import platform
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from lerobot_autotraces.cli import command
from lerobot_autotraces.world.raw_writers import write_scand_bag
from lerobot_autotraces.world.sample_data import arc_path


@dataclass
class BenchmarkConfig:
    # Folder for the generated bags (raw/, kept between runs) and the conversion output (out/, replaced).
    work_dir: Path = Path("outputs/convert_benchmark")
    # Number of bags to generate (alternately Spot and Jackal).
    bags: int = 20
    # Length of each bag in seconds.
    seconds: float = 60.0
    # Camera rate of the generated bags (Hz).
    camera_hz: float = 10.0
    # Odometry rate of the generated bags (Hz).
    odom_hz: float = 50.0
    # Camera resolution (SCAND's Spot camera is 1280x720).
    width: int = 1280
    height: int = 720
    # Converter worker processes.
    workers: int = 2
    # Store frames as video (true) or images.
    use_videos: bool = True


def _frames(cfg: BenchmarkConfig, yaws: np.ndarray, rng: np.random.Generator) -> list[np.ndarray]:
    """A smooth random panorama, scrolled with the heading: JPEG sizes like a real scene's."""
    texture = cv2.resize(rng.integers(0, 256, (18, 96, 3), dtype=np.uint8), (cfg.width * 3, cfg.height))
    shifts = ((yaws % (2 * np.pi)) / (2 * np.pi) * cfg.width * 2).astype(int)
    return [np.ascontiguousarray(texture[:, s : s + cfg.width]) for s in shifts]


def generate(cfg: BenchmarkConfig, raw: Path) -> None:
    """Write the bags that are missing (a bag is written to a temporary name, then renamed)."""
    raw.mkdir(parents=True, exist_ok=True)
    for i in range(cfg.bags):
        robot = "spot" if i % 2 == 0 else "jackal"
        path = raw / f"{chr(65 + i % 26)}_{robot.capitalize()}_bench_{i:03d}.bag"
        if path.exists():
            continue
        rng = np.random.default_rng(i)
        pose_times = np.arange(0.0, cfg.seconds, 1.0 / cfg.odom_hz)
        poses = arc_path(rng, len(pose_times), 1.0 / cfg.odom_hz)
        image_times = np.arange(0.01, cfg.seconds, 1.0 / cfg.camera_hz)
        yaws = np.interp(image_times, pose_times, poses[:, 2])
        partial = path.with_suffix(".partial")
        partial.unlink(missing_ok=True)
        write_scand_bag(partial, robot, image_times, _frames(cfg, yaws, rng), pose_times, poses)
        partial.rename(path)
        print(f"wrote {path} ({path.stat().st_size / 1e6:.0f} MB)", flush=True)


@command("convert_throughput")
def main(cfg: BenchmarkConfig) -> None:
    raw, out = cfg.work_dir / "raw", cfg.work_dir / "out"
    generate(cfg, raw)
    command = [  # --overwrite replaces an earlier conversion there, and only a conversion
        str(Path(sys.executable).parent / "autotraces-convert"),
        "--source=scand",
        f"--raw_dir={raw}",
        f"--output_dir={out}",
        "--overwrite=true",
        f"--workers={cfg.workers}",
        f"--use_videos={str(cfg.use_videos).lower()}",
    ]
    start = time.perf_counter()
    subprocess.run(command, check=True, env=dict(os.environ, HF_HUB_OFFLINE="1"))
    wall = time.perf_counter() - start
    report = json.loads((out / "conversion_report.json").read_text())
    seconds = {key: round(value, 1) for key, value in report["seconds"].items()}
    print(" ".join(command))
    print(
        f"machine: {platform.machine()} {os.cpu_count()} CPUs, {platform.platform()}; bags: {cfg.bags} x "
        f"{cfg.seconds:g} s, {cfg.width}x{cfg.height} at {cfg.camera_hz:g} Hz; workers: {cfg.workers}"
    )
    print(
        f"files converted: {report['files_converted']} of {report['files_found']}; frames: {report['frames']}"
    )
    print(f"stage seconds (summed over workers): {seconds}; command wall time {wall:.1f} s")
    fps = report["frames_per_second"]
    print(f"frames per second: {fps:.2f} (report), {report['frames'] / wall:.2f} (command, with start-up)")


if __name__ == "__main__":
    main()
