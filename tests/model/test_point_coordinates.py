"""The point parameterisations train, decode to metres and survive a checkpoint round trip."""

import pytest
import torch

from lerobot_autotraces.eval.baselines import constant_velocity
from lerobot_autotraces.model.point_coordinates import (
    PointCoordinates,
    before_previous_in_row,
    previous_in_row,
    waypoint_scale,
)
from lerobot_autotraces.modeling_autotraces import AutoTracesPolicy
from lerobot_autotraces.prompting.batch_keys import QUESTION_PREFIX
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
    assert torch.equal(coords.to_metres(points - previous, previous, previous), points)
    steps = torch.tensor([[[1.0, 0.0], [1.0, 1.0]]])
    assert coords.cumulative_to_metres(steps, torch.zeros(1, 2)).tolist() == [[[1, 0], [2, 1]]]
    with pytest.raises(ValueError, match="point_coordinates"):
        PointCoordinates("feet")


def test_velocity_residuals_are_offsets_from_the_step_before_repeated():
    points = torch.tensor([[1.0, 0.0], [2.0, 1.0], [3.5, 2.0], [5.0, 5.0], [6.0, 5.0]])
    rows = torch.tensor([0, 0, 0, 1, 1])
    at_t_minus_1 = torch.tensor([[-1.0, 0.0], [-2.0, 1.0]])
    before = before_previous_in_row(points, rows, at_t_minus_1)
    # The first of a row starts from t-1, the second from t (the origin).
    assert before.tolist() == [[-1, 0], [0, 0], [1, 0], [-2, 1], [0, 0]]
    previous = previous_in_row(points, rows)
    coords = PointCoordinates("velocity_residual")
    zero = torch.zeros_like(points)
    repeated = coords.to_metres(zero, previous, before)
    assert repeated.tolist() == [[1, 0], [2, 0], [3, 2], [2, -1], [10, 10]]  # the step before, repeated
    assert torch.equal(coords.to_metres(points - repeated, previous, before), points)
    # One pass (`fixed`): zero outputs are constant velocity from the step t-1 -> t.
    outputs = torch.zeros(2, 3, 2)
    rolled = coords.cumulative_to_metres(outputs, at_t_minus_1)
    assert rolled.tolist() == [[[1, 0], [2, 0], [3, 0]], [[2, -1], [4, -2], [6, -3]]]


@pytest.mark.slow
def test_an_untrained_velocity_residual_head_drives_at_constant_velocity(sample_dataset_root):
    """With the PointHead's output zero, the decoded answer is the constant-velocity baseline exactly: the
    history reaches the answer before anything is learned."""
    policy, pre, _, dataset = build(sample_dataset_root, point_coordinates="velocity_residual")
    last = policy.model.point_head.mlp[2]
    torch.nn.init.zeros_(last.weight)
    torch.nn.init.zeros_(last.bias)
    policy.eval()
    raw = inference_batch(dataset, [4, 12, 30], [4, 4, 4])
    question = policy._model_inputs(pre(dict(raw)), QUESTION_PREFIX)
    ids = policy.model.token_ids
    steps = iter([ids.start] + [ids.point] * 4 + [ids.end, policy.model.tokenizer.eos_token_id])

    def forced(hidden: torch.Tensor) -> torch.Tensor:
        out = torch.full((hidden.shape[0], len(policy.model.tokenizer)), -1e9)
        out[:, next(steps)] = 0.0
        return out

    generated = policy.model.decode_tokens(question, 7, logits=forced)
    decoded = torch.stack([torch.stack(points) for points in generated.points])
    state = raw["observation.state"].float().reshape(3, -1).numpy()
    length = policy.config.history_length
    history, goal = state[:, : 2 * length].reshape(3, length, 2), state[:, 2 * length :]
    expected = torch.from_numpy(constant_velocity(history, goal, 4)).float()
    assert expected.abs().max() > 0.1  # the robot is moving in these samples
    torch.testing.assert_close(decoded, expected, atol=1e-5, rtol=0)


@pytest.mark.parametrize("mode", ["normalized", "increments", "velocity_residual"])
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
