"""Stage 2 teaches the answer to depend on the context: noisy fed points, the model's own predictions fed
back, history and camera dropout, both errors."""

import pytest
import torch

from lerobot_autotraces.geometry import compose_actions
from lerobot_autotraces.model.training_perturbations import (
    drop_camera,
    feed_own_predictions,
    perturb_fed_points,
)
from tests.fixtures import build, inference_batch, overfit, raw_batch

INDICES = [3, 13, 27, 40, 52, 66]
# Twelve samples over the three episodes: with six, 120 steps left the free-running error at 0.52 m.
OVERFIT_INDICES = [3, 8, 13, 18, 27, 33, 40, 45, 52, 60, 66, 70]
HORIZON = 4


def _train(policy, pre, dataset, steps: int, indices: list[int] = INDICES) -> list[dict]:
    policy.train()
    optimizer = torch.optim.AdamW([p for p in policy.parameters() if p.requires_grad], lr=3e-3)
    raw = raw_batch(dataset, indices)
    logs = []
    for _ in range(steps):
        loss, info = policy.forward(pre(dict(raw)))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        logs.append(info)
    policy.eval()
    return logs


def _predict(policy, pre, batch) -> torch.Tensor:
    return policy.predict_trajectory(pre(dict(batch))).waypoints[:, :HORIZON]


@pytest.mark.slow
def test_noise_reaches_only_the_fed_answer_points_and_dropout_only_the_history(sample_dataset_root):
    policy, pre, _, dataset = build(sample_dataset_root, fed_point_noise_m=0.5, history_dropout=1.0)
    inputs = policy._model_inputs(pre(raw_batch(dataset, INDICES)))
    perturbed = perturb_fed_points(inputs, policy.config.fed_point_noise_m, policy.config.history_dropout)
    known = inputs["point_times_known"]
    fed = inputs["point_input_mask"]
    answer = fed & known[..., 1]
    history = fed & known[..., 0] & ~known[..., 1]
    goal = fed & ~known[..., 0]
    before, after = inputs["point_values"], perturbed["point_values"]
    assert not torch.equal(before[answer], after[answer])
    assert torch.equal(after[history], torch.zeros_like(after[history]))
    assert torch.equal(before[goal], after[goal]) and int(goal.sum()) == len(INDICES)
    assert torch.equal(inputs["point_targets"], perturbed["point_targets"])  # targets stay exact


def test_own_predictions_replace_only_the_fed_answer_points(sample_dataset_root):
    policy, pre, _, dataset = build(sample_dataset_root)
    policy.eval()
    inputs = policy._model_inputs(pre(raw_batch(dataset, INDICES)))
    assert feed_own_predictions(policy.model, inputs, 0.0, 1) is inputs
    fed = feed_own_predictions(policy.model, inputs, 1.0, 1)
    answer = inputs["point_input_mask"] & inputs["point_times_known"][..., 1]
    before, after = inputs["point_values"], fed["point_values"]
    assert int(answer.sum()) > len(INDICES) and not torch.equal(before[answer], after[answer])
    assert not torch.isclose(before[answer], after[answer]).all(-1).any()  # every answer point replaced
    assert torch.equal(before[~answer], after[~answer])  # history and goal as they were
    assert all(torch.equal(inputs[k], fed[k]) for k in inputs if k != "point_values")  # targets stay exact


@pytest.mark.slow
def test_own_predictions_fed_for_every_waypoint_after_enough_passes_are_greedy_decoding(sample_dataset_root):
    """Pass k decodes waypoint k from the k - 1 points fed before it, as inference does: after T passes at
    rate 1 the fed answer is the free-running one."""
    policy, pre, _, dataset = build(sample_dataset_root, train_horizon_range=(HORIZON, HORIZON))
    overfit(policy, pre, dataset, INDICES)
    policy.eval()
    inputs = policy._model_inputs(pre(raw_batch(dataset, INDICES)))
    fed = feed_own_predictions(policy.model, inputs, 1.0, HORIZON)
    answer = inputs["point_input_mask"] & inputs["point_times_known"][..., 1]
    fed_answer = fed["point_values"][answer].reshape(len(INDICES), HORIZON, 2)
    greedy = _predict(policy, pre, inference_batch(dataset, INDICES, [HORIZON] * len(INDICES)))
    torch.testing.assert_close(fed_answer, greedy, atol=1e-3, rtol=0)
    once = feed_own_predictions(policy.model, inputs, 1.0, 1)["point_values"][answer]
    assert not torch.allclose(once.reshape(len(INDICES), HORIZON, 2), greedy, atol=1e-3)


def test_camera_dropout_feeds_every_frame_as_its_mean_colour(sample_dataset_root):
    policy, pre, _, dataset = build(sample_dataset_root, camera_dropout=1.0)
    batch = pre(raw_batch(dataset, INDICES))
    key = policy.config.video_key
    policy.train()
    withheld = drop_camera(batch, key, policy.config.camera_dropout)[key]
    assert withheld.shape == batch[key].shape and not torch.equal(withheld, batch[key])
    colours = withheld.flatten(-2)
    assert torch.equal(colours, colours[..., :1].expand_as(colours))  # one colour per frame and channel
    torch.testing.assert_close(colours[..., 0], batch[key].mean(dim=(-2, -1)))
    assert drop_camera(batch, key, 0.0) is batch


@pytest.mark.slow
def test_the_training_log_reports_teacher_forced_and_free_running_error(sample_dataset_root):
    policy, pre, _, dataset = build(sample_dataset_root, free_running_log_every=2)
    logs = _train(policy, pre, dataset, steps=3)
    assert all("point_l2_teacher" in log for log in logs)
    assert ["point_l2_free" in log for log in logs] == [True, False, True]
    assert all(log["point_l2_free"] > 0 for log in logs if "point_l2_free" in log)
    assert not policy.training


@pytest.mark.slow
def test_free_running_predictions_follow_a_changed_history(sample_dataset_root):
    """Overfit a few samples with noisy fed points: greedy decoding is near the truth and moves when the
    robot's past motion is changed."""
    predicted, truth, moved = _overfit_then_change_history(sample_dataset_root, fed_point_noise_m=0.5)
    assert (predicted - truth).norm(dim=-1).mean() < 0.35
    assert moved > 0.15


@pytest.mark.slow
def test_own_predictions_fed_back_teach_free_running_to_beat_the_mean_path(sample_dataset_root):
    """Overfit a few samples feeding half the answer points as the model's own: greedy decoding is closer to
    each truth than the samples' mean path is and moves when the robot's past motion is changed (measured:
    0.47 m against the mean path's 0.62; fed noise gets under 0.35 in the same steps)."""
    predicted, truth, moved = _overfit_then_change_history(sample_dataset_root, fed_own_prediction_rate=0.5)
    mean_path = truth.mean(0, keepdim=True)
    error, mean_path_error = (predicted - truth).norm(dim=-1).mean(), (mean_path - truth).norm(dim=-1).mean()
    assert error < 0.85 * mean_path_error, (error, mean_path_error)
    assert moved > 0.15, moved


def _overfit_then_change_history(root: str, **option) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(greedy waypoints, truth, mean displacement when the history is driven twice as fast) after 150 steps
    on OVERFIT_INDICES."""
    policy, pre, _, dataset = build(root, train_horizon_range=(HORIZON, HORIZON), **option)
    _train(policy, pre, dataset, steps=150, indices=OVERFIT_INDICES)
    batch = inference_batch(dataset, OVERFIT_INDICES, [HORIZON] * len(OVERFIT_INDICES))
    truth = compose_actions(raw_batch(dataset, OVERFIT_INDICES)["action"].float())[:, :HORIZON, :2]
    predicted = _predict(policy, pre, batch)
    faster = dict(batch)
    state = batch["observation.state"].clone()
    history = 2 * policy.config.history_length
    state[:, :history] *= 2.0  # the same path driven twice as fast
    faster["observation.state"] = state
    moved = (_predict(policy, pre, faster) - predicted).norm(dim=-1).mean()
    return predicted, truth, moved


@pytest.mark.slow
def test_frozen_frame_features_are_computed_once_and_equal_recomputing(sample_dataset_root):
    cached, pre, _, dataset = build(sample_dataset_root, freeze_vision=True)
    fresh, *_ = build(sample_dataset_root, freeze_vision=True, frame_feature_cache_size=0)
    fresh.load_state_dict(cached.state_dict())
    cached.eval()
    fresh.eval()
    batch = pre(inference_batch(dataset, INDICES, [HORIZON] * len(INDICES)))
    first = cached.predict_trajectory(dict(batch)).waypoints
    misses = cached.model.frame_cache.misses
    again = cached.predict_trajectory(dict(batch)).waypoints
    cache = cached.model.frame_cache
    assert cache.misses == misses and cache.hits >= misses  # nothing recomputed
    assert torch.allclose(first, again) and torch.allclose(
        first, fresh.predict_trajectory(dict(batch)).waypoints, atol=1e-5
    )
    trained, *_ = build(sample_dataset_root, freeze_vision=False)
    trained.eval()
    trained.predict_trajectory(dict(batch))
    assert len(trained.model.frame_cache) == 0  # a vision path that trains is never cached
