"""The configuration of `autotraces-demo`, a leaf: imported by its runner (demo.py), never importing it."""

from dataclasses import dataclass
from pathlib import Path


@dataclass
class DemoConfig:
    # Folder for everything the demo writes (raw files, datasets, runs, evaluations, report.md).
    output_dir: Path = Path("outputs/demo")
    # Tiny random backbone and a few steps: checks the pipeline in minutes, results mean nothing.
    quick: bool = False
    # Worker processes for the world and the converter.
    workers: int = 2
    # Seed of the world and of the splits.
    seed: int = 0
    # Samples evaluated per test set, spread over it (default: the scale's, 24; quick: 8).
    max_samples: int | None = None
