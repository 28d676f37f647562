"""The trajectory vocabulary: `<point>`, `<point_start>`, `<point_end>` in tokenizer and embeddings."""

from dataclasses import dataclass

import torch
from transformers import PreTrainedModel, PreTrainedTokenizerBase

POINT_TOKEN = "<point>"
POINT_START_TOKEN = "<point_start>"
POINT_END_TOKEN = "<point_end>"
TRAJECTORY_TOKENS = (POINT_TOKEN, POINT_START_TOKEN, POINT_END_TOKEN)


@dataclass(frozen=True)
class TrajectoryTokenIds:
    """Token ids of the trajectory vocabulary."""

    point: int
    start: int
    end: int

    def as_list(self) -> list[int]:
        return [self.point, self.start, self.end]


def add_trajectory_tokens(tokenizer: PreTrainedTokenizerBase) -> TrajectoryTokenIds:
    """Add the three tokens as special tokens (idempotent: the same ids on every call)."""
    missing = [t for t in TRAJECTORY_TOKENS if t not in tokenizer.get_vocab()]
    if missing:
        tokenizer.add_tokens(missing, special_tokens=True)
    ids = [tokenizer.convert_tokens_to_ids(t) for t in TRAJECTORY_TOKENS]
    return TrajectoryTokenIds(*ids)


def fit_embeddings_to_tokenizer(model: PreTrainedModel, tokenizer: PreTrainedTokenizerBase) -> None:
    """Grow the embedding matrix only when the tokenizer outgrew it; new rows start at the mean row.

    Many checkpoints (LLaVA-NeXT-Video-7B: 32064 rows for 32002 tokens) already have spare rows,
    and resizing mutates the shared config's vocab_size, so it is avoided when not needed.
    """
    rows = model.get_input_embeddings().weight.shape[0]
    if len(tokenizer) <= rows:
        return
    model.resize_token_embeddings(len(tokenizer), mean_resizing=False)
    with torch.no_grad():
        for matrix in (model.get_input_embeddings().weight, model.get_output_embeddings().weight):
            matrix[rows:] = matrix[:rows].mean(dim=0, keepdim=True)
