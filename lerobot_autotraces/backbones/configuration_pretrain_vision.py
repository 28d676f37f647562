"""The configuration of `autotraces-pretrain-vision`, a leaf: imported by its runner (pretrain_vision.py),
never importing it."""

from dataclasses import dataclass, field

from .world_vision import VisionPretrainingConfig


@dataclass
class PretrainVisionConfig:
    # Corpus and training of the tower; the defaults are what `--policy.backbone=smollm2` loads.
    pretraining: VisionPretrainingConfig = field(default_factory=VisionPretrainingConfig)
    # Pretrain again, replacing the cached tower of these settings.
    force: bool = False
