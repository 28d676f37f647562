"""A Llama-style SentencePiece tokenizer (Metaspace `▁` word boundaries, as LLaVA-NeXT-Video-7B's) keeps the
answer layout exact: a `point` answer is `<point_start> <point>xT <point_end> EOS` with no `▁` piece
around the added tokens, a well-formed generation counts as executed, and `text` answers survive the
round trip through the decoder."""

import pytest
import torch
from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
from transformers import CLIPVisionConfig, PreTrainedTokenizerFast

from lerobot_autotraces.backbones.llava import build_processor
from lerobot_autotraces.backbones.tiny import CORPUS, SPECIAL_TOKENS, VISION_CONFIG, tiny_model
from lerobot_autotraces.model.generation import point_answer_executed
from lerobot_autotraces.processor_autotraces import AutoTracesPromptStep
from lerobot_autotraces.prompting.batch_keys import QUESTION_PREFIX, TRAJECTORY_PREFIX
from lerobot_autotraces.prompting.text_trajectory import format_trajectory, parse_trajectory
from tests.fixtures import build, inference_batch, raw_batch

METASPACE = "▁"
PROMPT_TEXT = "USER: <video>\nPast 8 waypoints (metres, x forward, y left):\nGoal: ASSISTANT: [(0.61, -0.02)]"


def metaspace_tokenizer() -> PreTrainedTokenizerFast:
    tokenizer = Tokenizer(models.BPE(unk_token="<unk>"))
    tokenizer.pre_tokenizer = pre_tokenizers.Metaspace(replacement=METASPACE, prepend_scheme="always")
    tokenizer.decoder = decoders.Metaspace(replacement=METASPACE, prepend_scheme="always")
    trainer = trainers.BpeTrainer(
        vocab_size=600, special_tokens=list(SPECIAL_TOKENS.values()), show_progress=False
    )
    tokenizer.train_from_iterator(["\n".join([*CORPUS, PROMPT_TEXT])], trainer)
    return PreTrainedTokenizerFast(tokenizer_object=tokenizer, model_max_length=2048, **SPECIAL_TOKENS)


@pytest.fixture(scope="module")
def sentencepiece_backbone(tmp_path_factory) -> str:
    """A tiny LLaVA-NeXT-Video whose tokenizer splits words the SentencePiece way, saved as a hub folder."""
    folder = tmp_path_factory.mktemp("sentencepiece")
    processor = build_processor(metaspace_tokenizer(), CLIPVisionConfig(**VISION_CONFIG))
    tiny_model(processor).save_pretrained(folder)
    processor.save_pretrained(folder)
    return str(folder)


def test_the_tokenizer_is_a_metaspace_one(sentencepiece_backbone):
    tokenizer = PreTrainedTokenizerFast.from_pretrained(sentencepiece_backbone)
    pieces = tokenizer.tokenize("the robot turns left")
    assert pieces[0].startswith(METASPACE) and all(p.startswith(METASPACE) or len(p) for p in pieces)


def test_point_answers_keep_the_exact_layout(sentencepiece_backbone, sample_dataset_root):
    policy, pre, _, dataset = build(sample_dataset_root, backbone=sentencepiece_backbone)
    batch = pre(raw_batch(dataset, [3, 9]))
    ids = policy.model.token_ids
    eos = policy.model.tokenizer.eos_token_id
    labels_and_horizons = zip(
        batch[TRAJECTORY_PREFIX + "labels"], batch[TRAJECTORY_PREFIX + "horizon"], strict=True
    )
    for labels, horizon in labels_and_horizons:
        answer = [int(t) for t in labels if t != -100]
        assert answer == [ids.start] + [ids.point] * int(horizon) + [ids.end, eos]
        assert point_answer_executed(answer, int(horizon), ids, eos)
    # A generation that writes exactly that layout is executed: IEAcc measures the model, not the tokenizer.
    question = policy._model_inputs(pre(inference_batch(dataset, [3, 9], [4, 4])), QUESTION_PREFIX)
    well_formed = [ids.start] + [ids.point] * 4 + [ids.end, eos]

    steps = iter(well_formed)

    def forced(hidden: torch.Tensor) -> torch.Tensor:
        out = torch.full((hidden.shape[0], len(policy.model.tokenizer)), -1e9)
        out[:, next(steps)] = 0.0
        return out

    generated = policy.model.decode_tokens(question, len(well_formed), logits=forced)
    assert generated.tokens == [well_formed, well_formed] and generated.stopped == [True, True]
    assert all(len(points) == 4 for points in generated.points)


def test_text_answers_round_trip_through_the_sentencepiece_decoder(
    sentencepiece_backbone, sample_dataset_root
):
    step = AutoTracesPromptStep(backbone=sentencepiece_backbone, trajectory_mode="text", video_frames=2)
    tokenizer = step.builder.tokenizer
    future = torch.tensor([[0.61, 0.02], [1.23, -0.07], [1.8, 0.19]])
    encoded = step.builder.encode(torch.zeros(8, 2), torch.tensor([4.0, 1.0]), "go", 3, future=future)
    answer = [t for t, label in zip(encoded.input_ids, encoded.labels, strict=True) if label != -100]
    text = tokenizer.decode(answer, skip_special_tokens=True)
    assert text.strip() == format_trajectory(future, 2)
    waypoints, well_formed = parse_trajectory(text, 3)
    assert well_formed
    torch.testing.assert_close(waypoints, future)
