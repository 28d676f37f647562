"""Questions are rendered with the backbone processor's chat template: LLaVA-NeXT-Video's
`USER: ... ASSISTANT:` and LLaVA-OneVision's ChatML, each ending where the answer starts; both train and
generate."""

import pytest
import torch

from lerobot_autotraces.processor_autotraces import AutoTracesPromptStep
from lerobot_autotraces.prompting.batch_keys import QUESTION_PREFIX
from lerobot_autotraces.prompting.chat_format import LLAVA_NEXT_VIDEO_TEMPLATE
from tests.fixtures import ONEVISION_CHAT_TEMPLATE, build, inference_batch, raw_batch, save_tiny_onevision

TASK = "Go to the door."


def _question(step: AutoTracesPromptStep) -> str:
    builder = step.builder
    return builder._question(TASK, torch.zeros(2, 2), torch.tensor([1.0, 2.0]), builder.trajectory_request(5))


@pytest.fixture(scope="module")
def onevision(tmp_path_factory) -> str:
    return str(save_tiny_onevision(tmp_path_factory.mktemp("onevision"), ONEVISION_CHAT_TEMPLATE))


def test_llava_next_video_asks_as_user_and_opens_the_assistant_turn():
    step = AutoTracesPromptStep(backbone="tiny", video_frames=2)
    assert step.builder.chat_template == LLAVA_NEXT_VIDEO_TEMPLATE  # the tiny processor has no template
    question = _question(step)
    assert question.startswith(f"USER: <video>\n{TASK}\nThe video has 2 frames at 1 fps")
    assert question.endswith("Predict the next 5 waypoints, one every 1 s. ASSISTANT:")


def test_llava_onevision_asks_in_chatml(onevision):
    question = _question(AutoTracesPromptStep(backbone=onevision, video_frames=2))
    assert question.startswith(f"<|im_start|>user\n<video>\n{TASK}\n")
    assert question.endswith(
        "Predict the next 5 waypoints, one every 1 s.<|im_end|>\n<|im_start|>assistant\n"
    )
    assert "USER:" not in question and "ASSISTANT:" not in question


@pytest.mark.slow
def test_a_chatml_backbone_trains_and_generates(onevision, sample_dataset_root):
    policy, pre, _, dataset = build(sample_dataset_root, backbone=onevision)
    loss, _ = policy.forward(pre(raw_batch(dataset, [5, 6])))
    assert torch.isfinite(loss)
    batch = pre(inference_batch(dataset, [5, 9], [3, 3]))
    ids = batch[QUESTION_PREFIX + "input_ids"]
    im_end = policy.model.tokenizer.convert_tokens_to_ids("<|im_end|>")
    assert (ids == im_end).sum(1).tolist() == [1, 1]  # the user turn is closed; the assistant's is open
    policy.eval()
    prediction = policy.predict_trajectory(batch)
    assert prediction.waypoints.shape == (2, 3, 2) and torch.isfinite(prediction.waypoints).all()
