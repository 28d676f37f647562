"""The paper's coordinates-only PointEncoder (`point_time_encoding=false`) learns to close after T points."""

import pytest
import torch

from tests.fixtures import build, inference_batch, raw_batch


@pytest.mark.slow
def test_coordinates_only_encoder_learns_every_trained_horizon(sample_dataset_root):
    # Nothing in its inputs counts the answer's points: the LLM must learn to stop after T of them.
    policy, pre, _, dataset = build(
        sample_dataset_root, point_time_encoding=False, train_horizon_range=(2, 4), lora_r=16, lora_alpha=16
    )
    assert policy.model.point_encoder.time_encoding is None
    indices = [2, 9, 15, 30]
    optimizer = torch.optim.AdamW([p for p in policy.parameters() if p.requires_grad], lr=1e-3)
    raw = raw_batch(dataset, indices)
    policy.train()
    for _ in range(700):  # each step draws every sample's T from the trained range again
        loss, _ = policy.forward(pre(dict(raw)))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    policy.eval()
    for horizon in (2, 3, 4):
        prediction = policy.predict_trajectory(pre(inference_batch(dataset, indices, [horizon] * 4)))
        assert prediction.executed.all(), (horizon, prediction.num_tokens)
        assert prediction.num_tokens.tolist() == [horizon + 3] * 4
