"""`"tiny"`: a random LLaVA-NeXT-Video small enough to build in-process for unit tests, from no files."""

from __future__ import annotations

from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
from transformers import (
    CLIPVisionConfig,
    LlamaConfig,
    LlavaNextVideoForConditionalGeneration,
    LlavaNextVideoProcessor,
    PreTrainedTokenizerFast,
)

from .llava import build_model, build_processor

VOCAB_SIZE = 512
SPECIAL_TOKENS = {"bos_token": "<s>", "eos_token": "</s>", "pad_token": "<pad>", "unk_token": "<unk>"}

# Fixed text the BPE merges are learnt from: the policy's prompt vocabulary, so prompts tokenize compactly.
CORPUS = (
    "The robot must navigate to the goal while it avoids every obstacle and person on the way.",
    "You see the last 8 frames of the front camera at 1 fps, the history of past positions and the goal.",
    "Predict the next waypoints: 5, 10, 15 or 20 future points, one point per second, in metres.",
    "History: (0.0, 0.0), (-0.52, 0.01), (-1.04, 0.03), (-1.57, 0.08). Goal: (4.25, -1.50).",
    "Waypoints: (0.61, 0.02), (1.23, 0.07), (1.80, 0.19), (2.36, 0.40), (2.91, 0.66).",
    "Turn left at the corner, then go straight along the hallway and turn right at the door.",
    "A person is walking toward the robot on the left; keep to the right and slow down.",
    "An obstacle blocks the path ahead, so the robot turns left, passes it and returns to the path.",
    "The sidewalk is crowded: two people stand near the bench and a cyclist comes from the right.",
    "Step 1: find the obstacles and the agents. Step 2: choose the action the robot can execute.",
    "Meta-actions: S S L L S R R S. The robot goes straight, turns left, then turns right.",
    "Frames: 8, fps: 1, horizon: 12 seconds. Numbers: 0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18 19 20.",
    "Keep a safe distance from pedestrians, yield to people crossing and stay on the walkway.",
    "The goal is 6.5 metres ahead and 2.0 metres to the left; the path bends gently toward it.",
    "Is the way clear? Yes: no person and no obstacle in front, so the robot goes straight!",
    "x forward, y left; positive y means left, negative y means right; yaw is the heading angle.",
    "The trajectory curves to the right around a parked car, then straightens toward the goal.",
    "Social navigation: pass people on their left, do not cut through groups, wait at doors.",
)


def tiny_tokenizer() -> PreTrainedTokenizerFast:
    """Byte-level BPE trained on `CORPUS`: any text encodes, the ids are the same on every machine."""
    tokenizer = Tokenizer(models.BPE())
    tokenizer.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tokenizer.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=VOCAB_SIZE,
        special_tokens=list(SPECIAL_TOKENS.values()),
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
        show_progress=False,
    )
    tokenizer.train_from_iterator(CORPUS, trainer)
    return PreTrainedTokenizerFast(tokenizer_object=tokenizer, model_max_length=2048, **SPECIAL_TOKENS)


VISION_CONFIG = {
    "hidden_size": 32,
    "intermediate_size": 64,
    "num_hidden_layers": 2,  # vision_feature_layer=-2 needs two
    "num_attention_heads": 2,
    "image_size": 56,
    "patch_size": 14,  # 4x4 patches pool to 2x2 = 4 tokens per frame
}


def tiny_processor() -> LlavaNextVideoProcessor:
    return build_processor(tiny_tokenizer(), CLIPVisionConfig(**VISION_CONFIG))


def tiny_model(processor: LlavaNextVideoProcessor) -> LlavaNextVideoForConditionalGeneration:
    tokenizer = processor.tokenizer
    text_config = LlamaConfig(
        hidden_size=64,
        intermediate_size=128,
        num_hidden_layers=2,
        num_attention_heads=4,
        num_key_value_heads=2,
        vocab_size=len(tokenizer),
        max_position_embeddings=tokenizer.model_max_length,
        bos_token_id=tokenizer.bos_token_id,
        eos_token_id=tokenizer.eos_token_id,
        pad_token_id=tokenizer.pad_token_id,
    )
    return build_model(processor, CLIPVisionConfig(**VISION_CONFIG), text_config)
