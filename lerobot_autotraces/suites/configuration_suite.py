"""The configuration of `autotraces-benchmark` (a suite YAML), a leaf: imported by its runner
(benchmark.py) and by the demo, never importing them."""

from dataclasses import dataclass, field
from typing import Any

from ..backbones.world_vision import VisionPretrainingConfig
from ..configuration_autotraces import SETTING_RANGES
from ..utils.setting_ranges import Range
from ..world.configuration_synthetic import SyntheticDataSpec
from .claims import ClaimSpec
from .closed_loop_suite import ClosedLoopSpec, Families, closed_loop_families

# The range of each suite-wide size (a method's own are its commands').
SUITE_RANGES: dict[str, Range] = {
    "batch_size": Range(1, 4096, whole=True),
    "max_samples": Range(1, 10_000_000, whole=True, optional=True),
    "learning_curve_samples": Range(1, 10_000_000, whole=True, optional=True),
    "sensitivity_samples": Range(0, 100_000, whole=True, optional=True),
    "learning_curve_horizon": SETTING_RANGES["max_horizon"],
}
# The range of each method's own size.
METHOD_RANGES: dict[str, Range] = {"sensitivity_samples": SUITE_RANGES["sensitivity_samples"]}


@dataclass
class DatasetSpec:
    # Short name used in tables and folder names.
    name: str
    # Root of the LeRobotDataset.
    root: str
    # Repository id (any string for a local dataset).
    repo_id: str = "local/dataset"


@dataclass
class MethodSpec:
    # Name shown in tables and plots.
    name: str
    # A built-in baseline (constant_velocity, goal_line): nothing to train; or `state_ceiling`, the
    # history-and-goal MLP fitted on train_dataset (best validation_dataset point, seconds on a CPU), or
    # `privileged_ceiling`, the same MLP also fed the simulator's perception (autotraces-world data only).
    baseline: str | None = None
    # An existing checkpoint (directory or hub id): nothing to train.
    checkpoint: str | None = None
    # Arguments for stock lerobot-train (e.g. --policy.type=act ...); dataset and output are added.
    # `{checkpoint:NAME}` stands for the last checkpoint of the suite's earlier method NAME.
    train_args: list[str] = field(default_factory=list)
    # Start the policy's ResNet-18 (ACT, Diffusion) from the one pretrained on the world's renderings
    # (`autotraces-init-policy`) instead of random weights; train_args then name --policy.type as usual.
    world_pretrained_backbone: bool = False
    # False: a training stage other methods start from (e.g. stage 1), not evaluated itself.
    evaluate: bool = True
    # Evaluate every checkpoint the run saves on the validation set (--save_freq sets the points).
    learning_curve: bool = False
    # Horizons this method is evaluated at (None = the suite's); claims compare the common ones.
    horizons: list[int] | None = None
    # Policy config fields set when its checkpoints are evaluated (open loop, learning curves, closed loop),
    # never in training, e.g. {noise_scheduler_type: DDIM, num_inference_steps: 10}; a field the
    # checkpoint's config lacks is refused. A finished evaluation is reused only with the same overrides.
    eval_policy_overrides: dict[str, Any] = field(default_factory=dict)
    # Its samples per test set predicted again with an input withheld (None: the suite's
    # `sensitivity_samples`; 0: none), e.g. fewer for a method whose answers are long to generate.
    sensitivity_samples: int | None = None


@dataclass
class BenchmarkConfig:
    # Suite name.
    name: str = "benchmark"
    # Build the data from the synthetic world (train, val, a held-out split and a held-out scene family).
    synthetic: SyntheticDataSpec | None = None
    # Dataset every trained method learns from.
    train_dataset: DatasetSpec | None = None
    # Validation set of the learning curves (settings are chosen on it, never on a test set).
    validation_dataset: DatasetSpec | None = None
    # Test sets every method is evaluated on (cross-scene suites list other datasets here).
    test_datasets: list[DatasetSpec] = field(default_factory=list)
    # Methods of the suite.
    methods: list[MethodSpec] = field(default_factory=list)
    # Orderings to check on every test set (paired difference with a bootstrap over recordings).
    claims: list[ClaimSpec] = field(default_factory=list)
    # Where runs, evaluations and the combined report go.
    output_dir: str = "outputs/benchmark"
    # Horizons T.
    horizons: list[int] = field(default_factory=lambda: [5, 8, 10])
    # Evaluate at most this many samples per test set (None = all).
    max_samples: int | None = None
    # Samples per test set predicted again with the camera, history or goal withheld (None: autotraces-eval's
    # default, 32; 0: none).
    sensitivity_samples: int | None = None
    # Horizon of the learning curves.
    learning_curve_horizon: int = 10
    # Validation samples per learning-curve point (None = all).
    learning_curve_samples: int | None = None
    # Evaluation batch size.
    batch_size: int = 8
    # Torch device for evaluation.
    device: str = "cpu"
    # Let checkpoints' backbones run their own modelling code when evaluated (never read from a checkpoint).
    trust_remote_code: bool = False
    # Also drive seeded episodes of the social-navigation environment with the methods and references.
    closed_loop: ClosedLoopSpec | None = None
    # The world corpus and training of the ResNet-18 that `world_pretrained_backbone` methods start from.
    world_resnet_pretraining: VisionPretrainingConfig = field(default_factory=VisionPretrainingConfig)

    def closed_loop_families(self) -> Families | None:
        """The families the closed-loop section runs (None without one)."""
        if self.closed_loop is None:
            return None
        return closed_loop_families(self.closed_loop, self.synthetic)

    def closed_loop_curve_methods(self) -> list[str]:
        """Methods that drive closed-loop learning-curve episodes at every saved checkpoint."""
        spec = self.closed_loop
        if spec is None or not spec.learning_curve_episodes:
            return []
        if spec.learning_curve_methods is not None:
            return list(spec.learning_curve_methods)
        return [m.name for m in self.methods if m.learning_curve]
