"""ACT and Diffusion from world-pretrained perception: the ResNet-18 it learns, the policy it starts, and
what lerobot-train and a suite make of it."""

import json

import pytest
import torch
from lerobot.policies.act.modeling_act import ACTPolicy
from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
from safetensors.torch import load_file

from lerobot_autotraces.backbones.world_vision import VisionPretrainingConfig
from lerobot_autotraces.baseline_perception.initial_policy import PERCEPTION_RECORD, main
from lerobot_autotraces.baseline_perception.world_resnet import (
    WEIGHTS,
    ensure_world_resnet,
    pretrain_world_resnet,
    torchvision_name,
)
from lerobot_autotraces.suites.benchmark import run_benchmark
from lerobot_autotraces.suites.configuration_suite import BenchmarkConfig, DatasetSpec, MethodSpec
from tests.fixtures import TINY_ACT_ARGS, TRAIN_ARGS, refusal

SMALL = VisionPretrainingConfig(scenes_per_family=1, poses_per_scene=4, epochs=1, batch_size=8)
SMALL_ARGS = [
    "--pretraining.scenes_per_family=1",
    "--pretraining.poses_per_scene=4",
    "--pretraining.epochs=1",
    "--pretraining.batch_size=8",
]


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("AUTOTRACES_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


def _assert_every_trunk_is(policy: torch.nn.Module, weights: dict[str, torch.Tensor]) -> None:
    """Every ResNet-18 weight of the policy (one trunk per camera or one shared) is the pretrained one."""
    trunk = {
        torchvision_name(k.split(".backbone.", 1)[1]): (k, v)
        for k, v in policy.state_dict().items()
        if ".backbone." in k
    }
    assert "layer4.1.conv2.weight" in trunk
    for name, (key, value) in trunk.items():
        assert torch.equal(value, weights[name]), key


@pytest.mark.slow
def test_pretraining_is_deterministic_for_a_seed():
    state, report = pretrain_world_resnet(SMALL)
    again, _ = pretrain_world_resnet(SMALL)
    assert all(torch.equal(state[k], again[k]) for k in state)
    # Every trunk weight torchvision names, BatchNorm statistics included (ACT freezes them as they are).
    assert set(state) >= {"conv1.weight", "bn1.running_mean", "layer4.1.bn2.running_var"}
    assert not any(k.startswith("fc.") for k in state)
    assert report["frames"] == 12 and report["config"]["seed"] == 0


@pytest.mark.slow
@pytest.mark.parametrize("policy_type", ["act", "diffusion"])
def test_the_initial_policy_carries_the_pretrained_resnet(policy_type, sample_dataset_root, cache, tmp_path):
    out = tmp_path / policy_type
    main(
        [
            f"--dataset.root={sample_dataset_root}",
            f"--policy.type={policy_type}",
            *SMALL_ARGS,
            f"--output_dir={out}",
        ]
    )
    weights = load_file(str(ensure_world_resnet(SMALL) / WEIGHTS))
    # Loaded as lerobot-train loads --policy.path: the ResNet-18 is the pretrained one, not a random one.
    policy = (ACTPolicy if policy_type == "act" else DiffusionPolicy).from_pretrained(out)
    _assert_every_trunk_is(policy, weights)
    assert policy.config.pretrained_backbone_weights is None  # nothing to download
    record = json.loads((out / PERCEPTION_RECORD).read_text())
    assert record["pretraining"]["config"]["scenes_per_family"] == 1
    stats = load_file(str(next(out.glob("policy_preprocessor_step_*_normalizer_processor.safetensors"))))
    assert any(k.startswith("observation.state") for k in stats)  # the dataset's stats travel with it


@pytest.mark.slow
def test_refusals_name_the_problem(sample_dataset_root, cache, tmp_path, capsys):
    common = [f"--dataset.root={sample_dataset_root}", *SMALL_ARGS]
    message = refusal(
        capsys,
        main,
        [
            *common,
            "--policy.type=diffusion",
            "--policy.use_group_norm=true",
            f"--output_dir={tmp_path / 'd'}",
        ],
    )
    assert "--policy.use_group_norm=false" in message
    (tmp_path / "taken").mkdir()
    message = refusal(capsys, main, [*common, "--policy.type=act", f"--output_dir={tmp_path / 'taken'}"])
    assert "exists" in message
    assert not (tmp_path / "d").exists() and not any((tmp_path / "taken").iterdir())


@pytest.mark.slow
def test_a_suite_trains_act_from_the_pretrained_resnet(sample_dataset_root, cache, tmp_path):
    data = DatasetSpec(name="sample", root=sample_dataset_root, repo_id="local/sample")
    train = [*TINY_ACT_ARGS, *TRAIN_ARGS, "--steps=2", "--save_freq=2"]
    cfg = BenchmarkConfig(
        name="perception",
        train_dataset=data,
        validation_dataset=data,
        test_datasets=[data],
        output_dir=str(tmp_path / "suite"),
        max_samples=4,
        batch_size=2,
        sensitivity_samples=0,
        world_resnet_pretraining=SMALL,
        methods=[MethodSpec(name="act-world", train_args=train, world_pretrained_backbone=True)],
    )
    run_benchmark(cfg)
    runs = tmp_path / "suite" / "runs"
    train_config = json.loads(
        (runs / "act-world" / "checkpoints" / "last" / "pretrained_model" / "train_config.json").read_text()
    )
    assert train_config["policy"]["pretrained_path"] == str(runs / "act-world.init")
    assert train_config["policy"]["chunk_size"] == 10  # the method's own policy arguments hold
    start = load_file(str(runs / "act-world.init" / "model.safetensors"))
    weights = load_file(str(ensure_world_resnet(SMALL) / WEIGHTS))
    assert torch.equal(start["model.backbone.layer1.0.conv1.weight"], weights["layer1.0.conv1.weight"])
    assert (tmp_path / "suite" / "eval" / "sample" / "act-world" / "metrics.json").is_file()
