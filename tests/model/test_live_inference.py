"""Live inference: one observation per call, as LeRobot's rollout and eval loops send them."""

import subprocess
import sys
from pathlib import Path

import pytest
import torch
from lerobot.datasets import LeRobotDataset
from safetensors.torch import load_file

from lerobot_autotraces.model.frame_buffer import FrameBuffer
from tests.fixtures import build, inference_batch, overfit, raw_batch

HORIZON = 4


@pytest.fixture(scope="module")
def trained(sample_dataset_root):
    """A tiny policy overfitted until it writes `<point>` answers, on a stride-2 video of 3 frames."""
    policy, pre, post, dataset = build(sample_dataset_root, video_frames=3, video_frame_stride=2)
    overfit(policy, pre, dataset, [2, 9, 15, 30], steps=80)
    return policy, pre, dataset


def _live(batch: dict) -> dict:
    """The observation a live loop sends at a frame: the current image and state only."""
    return {
        "observation.images.front": batch["observation.images.front"][:, -1],
        "observation.state": batch["observation.state"][:, -1],
        "task": batch["task"],
        "info": {"horizon": torch.full((len(batch["task"]),), HORIZON)},
    }


def test_frame_buffer_repeats_the_first_frame_until_enough_arrive():
    buffer = FrameBuffer(frames=3, stride=2)
    frames = [torch.full((1, 1, 1, 1), float(i)) for i in range(7)]
    clips = [buffer.push(frame)[0, :, 0, 0, 0].tolist() for frame in frames]
    # Frames t-4, t-2, t with indices before the start clamped to frame 0, as LeRobot's delta frames are.
    assert clips == [[0, 0, 0], [0, 0, 1], [0, 0, 2], [0, 1, 3], [0, 2, 4], [1, 3, 5], [2, 4, 6]]
    assert len(buffer) == 5
    buffer.clear()
    assert buffer.push(frames[6])[0, :, 0, 0, 0].tolist() == [6, 6, 6]
    with pytest.raises(ValueError, match="reset"):
        buffer.push(torch.zeros(2, 1, 1, 1))


@pytest.mark.slow
def test_prediction_ignores_the_batch_answer(trained):
    """A dataset sample carrying its `action` chunk gets the question, not its own answer."""
    policy, pre, dataset = trained
    indices = [2, 9, 15, 30]
    with_answer = raw_batch(dataset, indices)
    with_answer["info"] = {"horizon": torch.full((4,), HORIZON)}
    assert "action" in with_answer
    without = inference_batch(dataset, indices, [HORIZON] * 4)
    torch.manual_seed(1)
    a = policy.predict_action_chunk(pre(with_answer))
    first = policy.last_prediction
    torch.manual_seed(2)
    b = policy.predict_action_chunk(pre(without))
    second = policy.last_prediction
    assert first.num_tokens.tolist() == second.num_tokens.tolist()
    assert (first.num_tokens > 2).all(), "the overfitted policy should write an answer of points"
    assert torch.equal(a, b)
    assert first.waypoints.abs().sum() > 0


@pytest.mark.slow
def test_episode_fed_frame_by_frame_matches_the_dataset_sample(trained, sample_dataset_root):
    policy, pre, dataset = trained
    current_only = LeRobotDataset("local/sample", root=sample_dataset_root)
    episode = [i for i in range(len(current_only)) if int(current_only[i]["episode_index"]) == 1]
    full_history = (policy.config.video_frames - 1) * policy.config.video_frame_stride
    checked = {0, 2, full_history, full_history + 3}
    policy.reset()
    live = {}
    for t, index in enumerate(episode[: max(checked) + 1]):
        frame = raw_batch(current_only, [index])
        action = policy.select_action(
            pre(
                {
                    "observation.images.front": frame["observation.images.front"],
                    "observation.state": frame["observation.state"],
                    "task": frame["task"],
                    "info": {"horizon": torch.tensor([HORIZON])},
                }
            )
        )
        assert action.shape == (1, 3)
        if t in checked:
            live[t] = action, policy.last_prediction.waypoints
    for t, (action, waypoints) in live.items():
        policy.reset()
        chunk = policy.predict_action_chunk(pre(inference_batch(dataset, [episode[t]], [HORIZON])))
        assert torch.allclose(policy.last_prediction.waypoints, waypoints, atol=1e-6), t
        assert torch.allclose(chunk[:, 0], action, atol=1e-6), t


@pytest.mark.slow
def test_a_live_loop_runs_the_vision_tower_once_per_frame(trained, monkeypatch):
    policy, pre, dataset = trained
    embedded = []
    frame_embeds = policy.model.backbone.frame_embeds

    def counted(pixels):
        embedded.append(pixels.shape[1])
        return frame_embeds(pixels)

    monkeypatch.setattr(policy.model.backbone, "frame_embeds", counted)
    policy.reset()
    steps = 2 * policy.config.video_frames
    for index in range(steps):  # re-plans at every step, each on a clip of video_frames frames
        policy.select_action(pre(_live(raw_batch(dataset, [index]))))
    assert sum(embedded) == steps


def test_n_action_steps_replans_after_that_many_motions(sample_dataset_root):
    policy, pre, _, dataset = build(sample_dataset_root, n_action_steps=2)
    policy.eval()
    calls = []
    predict = policy.predict_action_chunk

    def counted(batch, **kwargs):
        calls.append(1)
        return predict(batch, **kwargs)

    policy.predict_action_chunk = counted
    live = _live(raw_batch(dataset, [3, 11]))
    for _ in range(5):
        assert policy.select_action(pre(dict(live))).shape == (2, 3)
    assert len(calls) == 3
    # Every frame is kept, also those of steps that did not re-plan.
    assert len(policy._frames) == policy.config.video_frames
    policy.reset()
    assert len(policy._frames) == 0 and not policy._action_queue


@pytest.mark.slow
def test_a_clip_of_the_wrong_length_is_named(trained):
    policy, pre, dataset = trained
    batch = pre(inference_batch(dataset, [3], [HORIZON]))
    batch["observation.images.front"] = batch["observation.images.front"][:, :2]
    with pytest.raises(ValueError, match=r"not \(B, 3, C, H, W\)"):
        policy.predict_action_chunk(batch)


PREDICT_IN_A_NEW_PROCESS = """
import sys, torch
from lerobot.datasets import LeRobotDataset
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.datasets import LeRobotDatasetMetadata
from lerobot.processor import PolicyProcessorPipeline
from safetensors.torch import save_file
from lerobot_autotraces import AutoTracesPolicy
from tests.fixtures import inference_batch

checkpoint, root, out = sys.argv[1:4]
torch.manual_seed(int(sys.argv[4]))
policy = AutoTracesPolicy.from_pretrained(checkpoint).eval()
pre = PolicyProcessorPipeline.from_pretrained(checkpoint, config_filename="policy_preprocessor.json")
meta = LeRobotDatasetMetadata("local/sample", root=root)
delta = resolve_delta_timestamps(policy.config, meta)
dataset = LeRobotDataset("local/sample", root=root, delta_timestamps=delta)
chunk = policy.predict_action_chunk(pre(inference_batch(dataset, [2, 9, 15, 30], [4] * 4)))
save_file({"chunk": chunk.contiguous()}, out)
"""


@pytest.mark.slow
def test_same_checkpoint_and_input_give_the_same_prediction_in_every_process(
    trained, sample_dataset_root, tmp_path
):
    policy, pre, dataset = trained
    policy.save_pretrained(tmp_path / "ckpt")
    pre.save_pretrained(tmp_path / "ckpt")
    here = policy.predict_action_chunk(pre(inference_batch(dataset, [2, 9, 15, 30], [HORIZON] * 4)))
    for seed in (0, 1):
        out = tmp_path / f"chunk{seed}.safetensors"
        run = subprocess.run(
            [
                sys.executable,
                "-c",
                PREDICT_IN_A_NEW_PROCESS,
                str(tmp_path / "ckpt"),
                sample_dataset_root,
                str(out),
                str(seed),
            ],
            capture_output=True,
            cwd=Path(__file__).parents[2],
        )
        assert run.returncode == 0, run.stderr[-3000:]
        assert torch.allclose(load_file(out)["chunk"], here, atol=1e-6)
