"""The inference speed options: applied by eval() only, close to float32, and never trained or saved."""

import pytest
import torch

from lerobot_autotraces.prompting.batch_keys import QUESTION_PREFIX
from tests.fixtures import build, inference_batch, tiny_config


def _prompt_hidden(policy, pre, dataset) -> torch.Tensor:
    """Last-layer states of a prefill on a real prompt (what every option must keep close)."""
    inputs = policy._model_inputs(pre(inference_batch(dataset, [3, 9], [5, 5])), QUESTION_PREFIX)
    embeds = policy.model.input_embeddings(inputs)
    mask = inputs["attention_mask"]
    position = (mask.cumsum(-1) - 1).clamp(min=0)
    with torch.no_grad():
        hidden, _ = policy.model.backbone.decode(embeds, mask, position)
    return hidden.float()


def _reference(sample_dataset_root):
    """Unmerged float32 weights (to load into the other policies) and their prompt states in eval()."""
    policy, pre, _, dataset = build(sample_dataset_root)
    weights = {k: v.clone() for k, v in policy.state_dict().items()}
    policy.eval()
    return weights, _prompt_hidden(policy, pre, dataset)


@pytest.mark.parametrize(
    ("option", "tolerance"), [({"inference_dtype": "bfloat16"}, 0.03), ({"inference_int8": True}, 0.1)]
)
@pytest.mark.slow
def test_a_lossy_option_stays_close_and_refuses_training_and_saving(
    sample_dataset_root, tmp_path, option, tolerance
):
    weights, reference = _reference(sample_dataset_root)
    policy, pre, _, dataset = build(sample_dataset_root, **option)
    policy.load_state_dict(weights)
    policy.eval()
    layers = policy.model.backbone.language_model.layers
    if "inference_dtype" in option:
        assert next(layers.parameters()).dtype == torch.bfloat16
    else:
        assert any(type(m).__module__.startswith("torch.ao.nn.quantized") for m in layers.modules())
    hidden = _prompt_hidden(policy, pre, dataset)
    relative = (hidden - reference).norm() / reference.norm()
    assert 0 < relative < tolerance
    prediction = policy.predict_trajectory(pre(inference_batch(dataset, [3, 9], [5, 5])))
    assert prediction.waypoints.shape == (2, 5, 2) and torch.isfinite(prediction.waypoints).all()
    name = next(iter(option))
    with pytest.raises(RuntimeError, match=f"Cannot train this policy.*{name}"):
        policy.train()
    with pytest.raises(RuntimeError, match=f"Cannot save this policy.*{name}"):
        policy.save_pretrained(tmp_path / "converted")
    assert not (tmp_path / "converted" / "model.safetensors").exists()


@pytest.mark.slow
def test_a_compiled_decode_step_predicts_what_the_eager_one_does(sample_dataset_root):
    weights, _ = _reference(sample_dataset_root)
    eager, pre, _, dataset = build(sample_dataset_root)
    compiled, _, _, _ = build(sample_dataset_root, compile_decode=True)
    for policy in (eager, compiled):
        policy.load_state_dict(weights)
        policy.eval()
    assert compiled.model.backbone.cached_step_model is not None
    assert eager.model.backbone.cached_step_model is None
    batch = pre(inference_batch(dataset, [3, 9], [6, 6]))
    expected, got = eager.predict_trajectory(batch), compiled.predict_trajectory(batch)
    assert got.num_tokens.tolist() == expected.num_tokens.tolist()
    assert (got.waypoints - expected.waypoints).abs().max() <= 1e-4
    compiled.train()  # not lossy: it trains on as before


def test_int8_needs_float32():
    with pytest.raises(ValueError, match="inference_int8 quantises a float32 model"):
        tiny_config(inference_int8=True, inference_dtype="bfloat16")
