"""The three point parameterisations train, decode to metres and survive a checkpoint round trip."""

import pytest
import torch

from lerobot_autotraces.model.point_coordinates import PointCoordinates, previous_in_row, waypoint_scale
from lerobot_autotraces.modeling_autotraces import AutoTracesPolicy
from tests.fixtures import build, inference_batch, raw_batch


def test_waypoint_scale_is_the_rms_of_past_waypoints():
    stats = {
        "mean": torch.tensor([-2.0, 0.0, -1.0, 0.0, 5.0, 5.0]),
        "std": torch.tensor([0.0, 1.0, 1.0, 3.0, 9, 9]),
    }
    scale = waypoint_scale(stats, history_length=2)
    assert torch.allclose(scale, torch.tensor([((4 + 0 + 1 + 1) / 2) ** 0.5, ((0 + 1 + 0 + 9) / 2) ** 0.5]))
    assert torch.equal(waypoint_scale(None, 2), torch.ones(2))


def test_increments_are_relative_to_the_previous_waypoint_of_the_same_sample():
    points = torch.tensor([[1.0, 0.0], [2.0, 1.0], [5.0, 5.0], [6.0, 5.0]])
    rows = torch.tensor([0, 0, 1, 1])
    previous = previous_in_row(points, rows)
    assert previous.tolist() == [[0, 0], [1, 0], [0, 0], [5, 5]]
    coords = PointCoordinates("increments")
    assert torch.equal(coords.to_metres(points - previous, previous), points)
    steps = torch.tensor([[[1.0, 0.0], [1.0, 1.0]]])
    assert coords.cumulative_to_metres(steps).tolist() == [[[1, 0], [2, 1]]]
    with pytest.raises(ValueError, match="point_coordinates"):
        PointCoordinates("feet")


@pytest.mark.parametrize("mode", ["normalized", "increments"])
@pytest.mark.slow
def test_each_parameterisation_trains_predicts_and_reloads(sample_dataset_root, tmp_path, mode):
    policy, pre, _, dataset = build(sample_dataset_root, point_coordinates=mode)
    if mode == "normalized":
        # From the dataset's stats.
        assert not torch.equal(policy.model.point_coordinates.scale, torch.ones(2))
    loss, info = policy.forward(pre(raw_batch(dataset, [3, 9])))
    loss.backward()
    assert info["point_loss"] > 0 and policy.model.point_head.mlp[2].weight.grad is not None
    policy.eval()
    batch = pre(inference_batch(dataset, [4, 12], [3, 3]))
    before = policy.predict_trajectory(batch).waypoints
    policy.save_pretrained(tmp_path)
    reloaded = AutoTracesPolicy.from_pretrained(tmp_path)
    assert torch.equal(reloaded.model.point_coordinates.scale, policy.model.point_coordinates.scale)
    assert torch.allclose(reloaded.predict_trajectory(batch).waypoints, before, atol=1e-6)
