"""Methods that start from world-pretrained perception: their initial policy, written once per arguments."""

import json
import logging
from dataclasses import asdict, replace
from pathlib import Path

import draccus

from ..backbones.world_vision import VisionPretrainingConfig
from ..baseline_perception.configuration_initial_policy import InitialPolicyConfig
from ..baseline_perception.initial_policy import write_initial_policy
from .configuration_suite import DatasetSpec
from .owned_paths import check_owned, remove_owned
from .training_runs import initial_policy_dir

logger = logging.getLogger(__name__)

# Inside the initial policy's folder: the arguments and pretraining settings it was written with.
ARGUMENTS_RECORD = "suite_arguments.json"


def policy_arguments(train_args: list[str]) -> list[str]:
    """The `--policy.*` arguments of a method's lerobot-train arguments: what shapes its policy."""
    return [arg for arg in train_args if arg.startswith("--policy.")]


def train_from_initial_policy(
    name: str,
    train_args: list[str],
    data: DatasetSpec,
    pretraining: VisionPretrainingConfig,
    run_dir: Path,
    runs_root: Path,
) -> list[str]:
    """Write (or reuse) the method's initial policy, ResNet-18 from world pretraining, and return the
    lerobot-train arguments that train from it (`--policy.path=`, the other arguments as given)."""
    folder = initial_policy_dir(run_dir)
    check_owned(folder, runs_root)
    dataset = [f"--dataset.repo_id={data.repo_id}", f"--dataset.root={data.root}"]
    arguments = [*policy_arguments(train_args), *dataset]
    recipe = {"arguments": arguments, "pretraining": asdict(pretraining)}
    record = folder / ARGUMENTS_RECORD
    if folder.exists() and not (record.is_file() and json.loads(record.read_text()) == recipe):
        logger.info("%s: removing the initial policy in %s, written with other arguments", name, folder)
        remove_owned(folder, runs_root)
    if not folder.exists():
        logger.info("%s: writing its initial policy (world-pretrained ResNet-18) to %s", name, folder)
        cfg = draccus.parse(InitialPolicyConfig, args=[*arguments, f"--output_dir={folder}"])
        write_initial_policy(replace(cfg, pretraining=pretraining))
        record.write_text(json.dumps(recipe, indent=1))
    # --policy.type would make lerobot-train build a fresh policy instead of loading this one.
    rest = [arg for arg in train_args if not arg.startswith("--policy.type=")]
    return [f"--policy.path={folder}", *rest]
