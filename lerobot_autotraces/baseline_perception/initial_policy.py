"""`autotraces-init-policy`: a LeRobot ACT or Diffusion policy whose ResNet-18 starts from world pretraining.

    autotraces-init-policy --dataset.root=DATA/train --policy.type=act --policy.chunk_size=20 \
        --policy.n_action_steps=20 --output_dir=outputs/act-world-init
    lerobot-train --policy.path=outputs/act-world-init --dataset.root=DATA/train ...

LeRobot takes a backbone's pretrained weights only as a torchvision weights name (ImageNet, downloaded),
so the pretrained start is written as a policy checkpoint instead: the policy built for the dataset as
`lerobot-train` builds it, its ResNet-18 loaded from `world_resnet.py`'s cache, everything else at its
own initialisation, and processors holding the dataset's stats. `lerobot-train --policy.path=` then trains
all of it as it trains any checkpoint (ACT's backbone at `optimizer_lr_backbone`).
"""

import json
import logging
from pathlib import Path

import torch
from lerobot.datasets import LeRobotDatasetMetadata
from lerobot.policies.factory import make_policy, make_pre_post_processors

from ..cli import command
from ..utils.cache_folders import publish_folder
from .configuration_initial_policy import InitialPolicyConfig
from .world_resnet import REPORT, ensure_world_resnet, load_world_resnet, torchvision_name

logger = logging.getLogger(__name__)

# Written beside the policy: where its ResNet-18 came from (the cache folder's pretraining report).
PERCEPTION_RECORD = "world_perception.json"


def _resnet_modules(policy) -> list[torch.nn.Module]:
    """The ResNet-18 trunk(s) of an ACT or Diffusion policy (ACT's under torchvision's names, Diffusion's
    under `nn.Sequential` indices: `torchvision_name` maps both)."""
    config = policy.config
    if config.type == "act":
        return [policy.model.backbone]  # IntermediateLayerGetter keeps torchvision's names
    if config.type == "diffusion":
        encoders = policy.diffusion.rgb_encoder  # one per camera with use_separate_rgb_encoder_per_camera
        encoders = encoders if isinstance(encoders, torch.nn.ModuleList) else [encoders]
        return [encoder.backbone for encoder in encoders]
    raise ValueError(f"--policy.type={config.type} has no ResNet-18 camera encoder; use act or diffusion")


def _check(cfg: InitialPolicyConfig) -> None:
    if cfg.policy is None:
        raise ValueError("--policy.type is required (act or diffusion)")
    if not cfg.dataset.root:
        raise ValueError("--dataset.root is required: the policy is shaped by the dataset it will train on")
    if not cfg.output_dir:
        raise ValueError("--output_dir is required")
    if Path(cfg.output_dir).exists():
        raise ValueError(f"--output_dir={cfg.output_dir} exists; give a new folder")
    if getattr(cfg.policy, "vision_backbone", None) != "resnet18":
        raise ValueError(
            f"--policy.vision_backbone={getattr(cfg.policy, 'vision_backbone', None)}: the world-pretrained "
            "encoder is a ResNet-18 (resnet18)"
        )
    if getattr(cfg.policy, "use_group_norm", False):
        raise ValueError(
            "--policy.use_group_norm=true replaces the ResNet-18's BatchNorm, whose pretrained statistics "
            "the weights need (LeRobot refuses group norm with pretrained weights too): pass "
            "--policy.use_group_norm=false"
        )


def write_initial_policy(cfg: InitialPolicyConfig) -> Path:
    """Build the policy for `cfg.dataset`, load the world-pretrained ResNet-18, save it with processors."""
    _check(cfg)
    # The dataset is checked before the pretraining, which can take many minutes.
    meta = LeRobotDatasetMetadata(cfg.dataset.repo_id, root=cfg.dataset.root)
    if not meta.camera_keys:
        raise ValueError(f"{cfg.dataset.root} has no camera: a ResNet-18 encoder has nothing to see")
    resnet = ensure_world_resnet(cfg.pretraining)
    weights = load_world_resnet(resnet)
    # The pretrained start replaces any torchvision weights name (which would be downloaded).
    cfg.policy.pretrained_backbone_weights = None
    policy = make_policy(cfg.policy, ds_meta=meta)
    for trunk in _resnet_modules(policy):
        missing = [k for k in trunk.state_dict() if torchvision_name(k) not in weights]
        if missing:
            raise ValueError(f"the policy's ResNet-18 has {missing[:3]}, which the pretrained trunk lacks")
        trunk.load_state_dict({k: weights[torchvision_name(k)] for k in trunk.state_dict()}, strict=True)
    preprocessor, postprocessor = make_pre_post_processors(cfg.policy, dataset_stats=meta.stats)
    record = {
        "resnet18": str(resnet),
        "pretraining": json.loads((resnet / REPORT).read_text()),
        "dataset": {"repo_id": cfg.dataset.repo_id, "root": str(cfg.dataset.root)},
    }

    def write(tmp: Path) -> None:
        policy.save_pretrained(tmp)
        preprocessor.save_pretrained(tmp)
        postprocessor.save_pretrained(tmp)
        (tmp / PERCEPTION_RECORD).write_text(json.dumps(record, indent=2) + "\n")

    target = publish_folder(Path(cfg.output_dir), write)
    logger.info("Wrote %s (%s, ResNet-18 from %s)", target, cfg.policy.type, resnet)
    return target


@command("autotraces-init-policy", bad_input=(ValueError, OSError))
def main(cfg: InitialPolicyConfig) -> None:
    print(write_initial_policy(cfg))


if __name__ == "__main__":
    main()
