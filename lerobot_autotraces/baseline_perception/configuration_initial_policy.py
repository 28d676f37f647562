"""The configuration of `autotraces-init-policy`, a leaf: imported by its runner (initial_policy.py), never
importing it."""

from dataclasses import dataclass, field

from lerobot.configs.policies import PreTrainedConfig

from ..backbones.world_vision import VisionPretrainingConfig
from ..eval.configuration_eval import DatasetRef


@dataclass
class InitialPolicyConfig:
    # The dataset the policy will train on: its features shape the policy, its stats fill its processors.
    dataset: DatasetRef = field(default_factory=DatasetRef)
    # The LeRobot policy with a ResNet-18 camera encoder (--policy.type=act or diffusion, and its fields).
    policy: PreTrainedConfig | None = None
    # Folder to write (what `lerobot-train --policy.path=` reads); refused if it exists.
    output_dir: str = ""
    # The world corpus and training of the ResNet-18 (pretrained once per settings, then cached).
    pretraining: VisionPretrainingConfig = field(default_factory=VisionPretrainingConfig)
