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
    # Compute with AVX2 kernels on 2 threads (PyTorch, MKL, oneDNN): any x86-64 machine with AVX2 then gives
    # README's numbers exactly; false: the machine's own kernels and threads (numbers within seeds' spread).
    portable_kernels: bool = True
