"""`autotraces-pretrain-vision`: pretrain (or load from the cache) the embedded default's vision tower.

    autotraces-pretrain-vision                     # what --policy.backbone=smollm2 loads; once, minutes
    autotraces-pretrain-vision --force=true        # again, replacing the cached tower
    autotraces-pretrain-vision --pretraining.epochs=12   # other settings: their own cache folder

Prints the cache folder's report: the probe's validation error against the median's, and the settings.
"""

import shutil

from ..cli import command
from . import load_backbone
from .configuration_pretrain_vision import PretrainVisionConfig
from .smollm2 import VISION_REPORT, ensure_world_vision, world_vision_dir


@command("autotraces-pretrain-vision", bad_input=(ValueError, OSError))
def main(cfg: PretrainVisionConfig) -> None:
    target = world_vision_dir(cfg.pretraining)
    if cfg.force and target.is_dir():
        shutil.rmtree(target)
    ensure_world_vision(load_backbone("smollm2-scratch"), cfg.pretraining, target)
    print(target / VISION_REPORT)
    print((target / VISION_REPORT).read_text(), end="")


if __name__ == "__main__":
    main()
