"""The configuration of `autotraces-eval` (open and closed loop): a leaf, imported by the runners
(`evaluate.py`, `closed_loop.py`) and by suites, never importing them."""

from dataclasses import dataclass, field
from typing import Any

from ..envs.configuration_social_nav import MAX_ENVS
from ..utils.setting_ranges import Range
from .metrics import Bootstrap

# Seeds are the scenes' and gymnasium's: whole numbers in [0, 2**32).
SEED_LIMIT = 2**32
# The range of each closed-loop option that sizes its time or memory (the seed's top is SEED_LIMIT less
# the episodes, checked with them).
CLOSED_LOOP_RANGES: dict[str, Range] = {
    "episodes": Range(1, 100_000, whole=True),
    "batch_size": Range(1, MAX_ENVS, whole=True),
    "n_action_steps": Range(1, 100, whole=True, optional=True),
    "steer_waypoint": Range(1, 100, whole=True),
    "max_plots": Range(0, 1000, whole=True),
}

DEFAULT_HORIZONS = (5, 8, 10)
LONG_HORIZONS = (12, 15, 18, 20)
# The range of each open-loop option that sizes the evaluation's memory or time; each of --horizons
# lies in the policy's max_horizon range.
OPEN_LOOP_RANGES: dict[str, Range] = {
    "batch_size": Range(1, 4096, whole=True),
    "num_workers": Range(0, 256, whole=True),
    "max_samples": Range(1, 10_000_000, whole=True, optional=True),
    "bootstrap_resamples": Range(0, 1_000_000, whole=True),
    "sensitivity_samples": Range(0, 100_000, whole=True),
}


@dataclass
class PolicyRef:
    # Checkpoint directory or hub id of any LeRobot policy (with its processors).
    path: str | None = None


@dataclass
class DatasetRef:
    # Root of the test LeRobotDataset.
    root: str = ""
    # Repository id (any string for a local dataset).
    repo_id: str = "local/test"


@dataclass
class ClosedLoopConfig:
    """Seeded episodes of the social-navigation environment: `autotraces-eval --closed_loop.*` and, with the
    suite's own additions, a suite's `closed_loop:` section."""

    # Scene family (corridor, plaza, office, street; default office).
    task: str | None = None
    # Several scene families instead (`corridor,plaza,street,office` or a list), each its own block of the
    # same seeds into OUT/<task>/ (compare_to: OTHER/<task>), with OUT/summary.json beside.
    tasks: list[str] | str | None = None
    # Episodes per family, seeds seed, seed + 1, ... (the same for every method).
    episodes: int = 20
    # Seed of the first episode.
    seed: int = 1000
    # An episode is truncated after this long (s).
    episode_time_s: float = 120.0
    # Environments stepped together (one batched policy call per step).
    batch_size: int = 8
    # Episodes drawn top-down in rollouts.png.
    max_plots: int = 6
    # Motions a policy executes before it re-plans (None = the checkpoint's n_action_steps).
    n_action_steps: int | None = None
    # Each step, drive towards this predicted waypoint (1 = the first, as the data's actions; a later one
    # steers along the arc through it, pure pursuit, re-planning every step). Ceilings and checkpoints.
    steer_waypoint: int = 1


@dataclass
class EvalConfig:
    policy: PolicyRef = field(default_factory=PolicyRef)
    dataset: DatasetRef = field(default_factory=DatasetRef)
    # Folder for metrics, tables, predictions and plots.
    output_dir: str = "outputs/eval"
    # Built-in baseline instead of a checkpoint: constant_velocity or goal_line (open loop); expert,
    # straight_to_goal or constant_velocity (closed loop).
    baseline: str | None = None
    # Horizons T to evaluate.
    horizons: list[int] = field(default_factory=lambda: list(DEFAULT_HORIZONS))
    # Add the long horizons 12, 15, 18, 20.
    long: bool = False
    # Samples per batch.
    batch_size: int = 8
    # Evaluate at most this many samples (None = all), spread evenly over the dataset.
    max_samples: int | None = None
    # Torch device.
    device: str = "cpu"
    # Dataloader workers.
    num_workers: int = 0
    # Name shown in tables and plots (default: the policy type or baseline).
    name: str | None = None
    # Let the policy's backbone run its own modelling code (a checkpoint can never ask for it).
    trust_remote_code: bool = False
    # Policy config fields set when the checkpoint is loaded, for this evaluation only (open and closed
    # loop), e.g. --policy_overrides='{noise_scheduler_type: DDIM, num_inference_steps: 10}'; a field the
    # checkpoint's config lacks is refused.
    policy_overrides: dict[str, Any] = field(default_factory=dict)
    # Resamples of recordings for the confidence intervals (0: no intervals).
    bootstrap_resamples: int = 2000
    # Seed of those resamples (the intervals are reproducible).
    bootstrap_seed: int = 0
    # Confidence level of the intervals.
    confidence: float = 0.95
    # Samples (of the evaluated ones, spread evenly) re-predicted with the camera, the history and the goal
    # withheld one at a time, for the input sensitivity (0 = none; more than are evaluated = all of them).
    # Costs about 4 x that many extra predictions.
    sensitivity_samples: int = 32
    # Another autotraces-eval output folder, of the same samples: paired differences against that method.
    compare_to: str | None = None
    # Closed loop instead: drive seeded episodes of the social-navigation environment (no dataset), e.g.
    # --closed_loop.task=office --closed_loop.episodes=20 (`--closed_loop={}`: every default).
    closed_loop: ClosedLoopConfig | None = None

    @property
    def all_horizons(self) -> list[int]:
        return sorted(set(self.horizons) | (set(LONG_HORIZONS) if self.long else set()))

    @property
    def bootstrap(self) -> Bootstrap | None:
        if self.bootstrap_resamples <= 0:
            return None
        return Bootstrap(self.bootstrap_resamples, self.bootstrap_seed, self.confidence)
