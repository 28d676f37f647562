"""The configuration of `autotraces-ceiling`, a leaf: imported by its runner (state_ceiling.py), never
importing it."""

from dataclasses import dataclass, field

from ..eval.configuration_eval import DatasetRef
from .ceiling_fit import CeilingFitConfig


@dataclass
class CeilingConfig:
    # Recordings the MLP is fitted on (the train split the learned methods were trained on).
    train: DatasetRef = field(default_factory=DatasetRef)
    # Recordings whose best point is kept (the validation split).
    validation: DatasetRef = field(default_factory=DatasetRef)
    # Recordings it is evaluated on, as `autotraces-eval` evaluates a checkpoint.
    dataset: DatasetRef = field(default_factory=DatasetRef)
    # Folder for metrics, tables, predictions and plots (as autotraces-eval writes them) and the fitted
    # ceiling in OUT/ceiling/ (what `autotraces-eval --policy.path=OUT/ceiling --closed_loop.*` drives).
    output_dir: str = "outputs/ceiling"
    # Horizons T to evaluate (the MLP is fitted up to the longest).
    horizons: list[int] = field(default_factory=lambda: [5, 8, 10])
    # Evaluate at most this many samples, spread evenly (the same as a compared evaluation's).
    max_samples: int | None = None
    # Also read the simulator's perception of each frame (autotraces-world recordings only): the
    # privileged-perception ceiling, named privileged_ceiling unless --name says otherwise.
    privileged: bool = False
    # Name shown in tables and plots (default: state_ceiling, or privileged_ceiling with --privileged).
    name: str | None = None
    # Another autotraces-eval output folder of the same samples: paired differences against that method.
    compare_to: str | None = None
    # Samples re-predicted with the camera, history and goal withheld (the camera never moves it).
    sensitivity_samples: int = 32
    # How the MLP is fitted.
    fit: CeilingFitConfig = field(default_factory=CeilingFitConfig)
