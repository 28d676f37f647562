"""Inference on folded adapters: the unmerged model's answers, with training and checkpoints untouched."""

import pytest
import torch
from peft.tuners.tuners_utils import BaseTunerLayer
from safetensors.torch import load_file

from tests.fixtures import build, inference_batch


@pytest.fixture(scope="module")
def trained_setup(sample_dataset_root):
    """A policy whose LoRA and token rows are far from their initial (no-op) values."""
    policy, pre, _, dataset = build(sample_dataset_root)
    torch.manual_seed(0)
    with torch.no_grad():
        for param in policy.model.vlm.parameters():
            if param.requires_grad:
                param.add_(torch.randn_like(param) * 0.05)
    return policy, pre, dataset


def _base_weights(policy) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in policy.model.vlm.state_dict().items() if "base_layer" in k}


def _merged(policy) -> list[bool]:
    return [m.merged for m in policy.model.vlm.modules() if isinstance(m, BaseTunerLayer)]


@pytest.mark.slow
def test_eval_folds_the_adapters_and_predicts_what_the_unmerged_model_does(trained_setup):
    policy, pre, dataset = trained_setup
    batch = pre(inference_batch(dataset, [3, 10, 17], [3, 4, 6]))
    policy.train()
    before = _base_weights(policy)
    policy.config.merge_adapters_at_inference = False
    policy.eval()
    assert not any(_merged(policy))
    unmerged = policy.predict_trajectory(batch)
    policy.train()
    policy.config.merge_adapters_at_inference = True
    policy.eval()
    assert _merged(policy) and all(_merged(policy))
    merged = policy.predict_trajectory(batch)
    assert (merged.waypoints - unmerged.waypoints).abs().max() <= 1e-4
    assert torch.equal(merged.num_tokens, unmerged.num_tokens)

    policy.train()  # training goes on from the weights it had
    assert not any(_merged(policy))
    for key, value in _base_weights(policy).items():
        assert torch.allclose(value, before[key], atol=1e-6), key


@pytest.mark.slow
def test_a_checkpoint_saved_in_eval_mode_holds_the_unmerged_weights(trained_setup, tmp_path, monkeypatch):
    policy, _, _ = trained_setup
    # As for a backbone that cannot be rebuilt from its name: the base weights are saved too.
    monkeypatch.setattr(policy.model.backbone, "weights_reproducible", False)
    policy.train()
    policy.save_pretrained(tmp_path / "train")
    policy.eval()
    policy.save_pretrained(tmp_path / "eval")
    assert all(_merged(policy))  # saving leaves the policy as it found it
    saved_in_train = load_file(tmp_path / "train" / "model.safetensors")
    saved_in_eval = load_file(tmp_path / "eval" / "model.safetensors")
    assert saved_in_train.keys() == saved_in_eval.keys()
    assert any("base_layer" in key for key in saved_in_train)
    for key, value in saved_in_train.items():
        assert torch.allclose(value, saved_in_eval[key], atol=1e-6), key
    policy.train()
