"""The three ways a policy answers with a trajectory: `point` (AutoTraces), `text` and `fixed`.

Each mode owns how its answer is written into a prompt, what stage 2 learns from it, how many tokens it
may generate and how a prediction is read back, so the prompt builder and the policy ask the mode and
never branch on its name. A new mode is one class here.
"""

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar, Protocol

import torch
from torch import Tensor
from transformers import PreTrainedTokenizerBase

from ..model.generation import GeneratedSequences, TrajectoryPrediction, hold_last, point_answer_executed
from ..model.point_coordinates import PointCoordinates
from ..model.point_modules import PointHead
from ..model.tokenization import POINT_TOKEN, TrajectoryTokenIds
from .text_trajectory import format_point, format_trajectory, parse_trajectory


class TrajectoryNetwork(Protocol):
    """What a mode needs of the network to read its answer back: generation, the last hidden states and the
    point modules (`AutoTracesNetwork` provides it; the modes never see the rest of it)."""

    tokenizer: PreTrainedTokenizerBase
    token_ids: TrajectoryTokenIds
    point_head: PointHead
    point_coordinates: PointCoordinates
    # History waypoints the question's end feeds again after `<point_start>` (the answer's opening).
    answer_opening_waypoints: int

    @property
    def max_new_tokens(self) -> int: ...

    def decode_tokens(
        self, inputs: dict[str, Tensor], max_new_tokens: int, allow_points: bool = True
    ) -> GeneratedSequences: ...

    def hidden_states(self, inputs: dict[str, Tensor]) -> Tensor: ...


@dataclass
class TrajectoryAnswer:
    """A stage-2 answer as the prompt builder appends it after the question."""

    ids: list[int]
    # Waypoints fed as `<point>` inputs after the question's history and goal (teacher forcing).
    fed_points: list[Tensor] = field(default_factory=list)
    # Waypoints the PointHead regresses, in the order of the answer's `<point>` tokens.
    targets: list[Tensor] = field(default_factory=list)
    # Position of each target's hidden state relative to its `<point>`: -1 is the state before it (the next
    # point is predicted), 0 the placeholder itself (one pass).
    target_offset: int = -1
    # Ids written before `ids` that inference writes too (the answer's opening): part of the question,
    # never learned.
    opening_ids: list[int] = field(default_factory=list)
    # Leading fed points that are the history's last waypoints again (timed as the history's, no target).
    reprised_points: int = 0


def point_answer_ids(token_ids: TrajectoryTokenIds, points: int) -> list[int]:
    """`<point_start> <point>xN <point_end>` as ids, not text: no tokenizer (byte-level BPE, or
    SentencePiece with its `▁` word boundaries) can slip a piece between them."""
    return [token_ids.start] + [token_ids.point] * points + [token_ids.end]


class TrajectoryMode:
    """One answer format: prompt layout, stage-2 targets, token budget and decoding."""

    name: ClassVar[str]
    # One line for the model card.
    description: ClassVar[str]
    # History and goal enter the prompt as `<point>` embeddings of the PointEncoder.
    feeds_points: ClassVar[bool] = True
    # Stage 2 learns the answer's tokens (cross-entropy through the text head).
    learns_answer_tokens: ClassVar[bool] = True
    # The answer's `<point>` placeholders hold a learned query embedding (nothing is fed back).
    uses_point_query: ClassVar[bool] = False
    # The answer is generated token by token (IEAcc and TPR describe that generation).
    generates_tokens: ClassVar[bool] = True
    # The answer can open with the history's last waypoints fed again (`answer_opening_waypoints`).
    opens_with_history: ClassVar[bool] = False

    def points_text(self, points: Tensor, decimals: int) -> str:
        """How known waypoints (history, goal) are written in the question."""
        return POINT_TOKEN * len(points)

    def requested_horizon(self, horizon: int, max_horizon: int) -> int:
        """The horizon the question asks for."""
        return horizon

    def answer_length(self, real_steps: int, horizon: int) -> int:
        """How many of a training sample's real future steps its answer holds."""
        return horizon

    def answer(
        self,
        future: Tensor | None,
        max_horizon: int,
        token_ids: TrajectoryTokenIds,
        tokenize: Callable[[str], list[int]],
        eos_token_id: int,
        decimals: int,
        opening: Tensor,
    ) -> TrajectoryAnswer | None:
        """The answer after a stage-2 question: the teacher-forced one for `future` (T, 2), or None.

        `opening` (K, 2) are the history waypoints it opens with (K = 0 for the modes that cannot)."""
        raise NotImplementedError

    def max_new_tokens(self, max_horizon: int) -> int:
        """Generation budget of a well-formed answer at the longest horizon, with slack for the closing."""
        raise NotImplementedError

    def predict(
        self, network: TrajectoryNetwork, inputs: dict[str, Tensor], horizons: Tensor
    ) -> TrajectoryPrediction:
        """Greedy waypoints (B, max(horizons), 2) and execution flags for encoded questions."""
        raise NotImplementedError


def _padded_prediction(
    points: list[Tensor], executed: list[bool], horizons: Tensor, result: GeneratedSequences, texts=None
) -> TrajectoryPrediction:
    """Waypoints of sample i valid up to horizons[i], its last one repeated beyond."""
    waypoints = torch.zeros(len(horizons), int(horizons.max()), 2)
    for i, (sample, horizon) in enumerate(zip(points, horizons.tolist(), strict=True)):
        waypoints[i, :horizon] = sample
        waypoints[i, horizon:] = sample[-1]
    num_tokens = torch.tensor([len(t) for t in result.tokens])
    return TrajectoryPrediction(waypoints, horizons, torch.tensor(executed), num_tokens, texts)


class PointMode(TrajectoryMode):
    """AutoTraces: each `<point>` of the answer is decoded by the PointHead and fed back encoded."""

    name = "point"
    description = "`point`: waypoints as `<point>` tokens (AutoTraces)"
    opens_with_history = True

    def answer(self, future, max_horizon, token_ids, tokenize, eos_token_id, decimals, opening):
        reprised = list(opening)
        opening_ids = [token_ids.start] + [token_ids.point] * len(reprised) if reprised else []
        if future is None:
            if not reprised:
                return None
            return TrajectoryAnswer(
                [], fed_points=reprised, opening_ids=opening_ids, reprised_points=len(reprised)
            )
        ids = point_answer_ids(token_ids, len(future)) + [eos_token_id]
        if reprised:  # `<point_start>` already opened the answer
            ids = ids[1:]
        return TrajectoryAnswer(
            ids,
            fed_points=reprised + list(future),
            targets=list(future),
            target_offset=-1,
            opening_ids=opening_ids,
            reprised_points=len(reprised),
        )

    def max_new_tokens(self, max_horizon: int) -> int:
        return max_horizon + 4

    def predict(self, network, inputs, horizons):
        result = network.decode_tokens(inputs, network.max_new_tokens, allow_points=True)
        eos = network.tokenizer.eos_token_id
        points, executed = [], []
        for tokens, decoded, horizon in zip(result.tokens, result.points, horizons.tolist(), strict=True):
            points.append(hold_last(decoded, horizon))
            opened = network.answer_opening_waypoints > 0
            executed.append(point_answer_executed(tokens, horizon, network.token_ids, eos, opened))
        return _padded_prediction(points, executed, horizons, result)


class TextMode(TrajectoryMode):
    """The LLaVA-Video baseline: waypoints written and read as coordinates in text."""

    name = "text"
    description = "`text`: waypoints written as coordinates (the LLaVA-Video baseline)"
    feeds_points = False

    def points_text(self, points: Tensor, decimals: int) -> str:
        return ", ".join(format_point(p, decimals) for p in points)

    def answer(self, future, max_horizon, token_ids, tokenize, eos_token_id, decimals, opening):
        if future is None:
            return None
        return TrajectoryAnswer(tokenize(" " + format_trajectory(future, decimals)) + [eos_token_id])

    def max_new_tokens(self, max_horizon: int) -> int:
        return 16 * max_horizon + 8

    def predict(self, network, inputs, horizons):
        result = network.decode_tokens(inputs, network.max_new_tokens, allow_points=False)
        texts = [network.tokenizer.decode(t, skip_special_tokens=True) for t in result.tokens]
        points, executed = [], []
        for text, stopped, horizon in zip(texts, result.stopped, horizons.tolist(), strict=True):
            sample, well_formed = parse_trajectory(text, horizon)
            points.append(sample)
            executed.append(well_formed and stopped)
        return _padded_prediction(points, executed, horizons, result, texts)


class FixedMode(TrajectoryMode):
    """The UrbanGPT-style ablation: `max_horizon` placeholders read by the PointHead in one pass."""

    name = "fixed"
    description = "`fixed`: one pass over a fixed number of placeholders (the UrbanGPT-style ablation)"
    learns_answer_tokens = False
    uses_point_query = True
    generates_tokens = False

    def requested_horizon(self, horizon: int, max_horizon: int) -> int:
        return max_horizon

    def answer_length(self, real_steps: int, horizon: int) -> int:
        return real_steps  # one pass learns every real step up to max_horizon

    def answer(self, future, max_horizon, token_ids, tokenize, eos_token_id, decimals, opening):
        # The placeholders are the question's end: inference reads them too.
        targets = [] if future is None else list(future[:max_horizon])
        return TrajectoryAnswer(point_answer_ids(token_ids, max_horizon), targets=targets, target_offset=0)

    def max_new_tokens(self, max_horizon: int) -> int:
        return 0

    def predict(self, network, inputs, horizons):
        hidden = network.hidden_states(inputs)
        placeholders = (inputs["input_ids"] == network.token_ids.point) & ~inputs["point_input_mask"]
        outputs = network.point_head(hidden[placeholders]).reshape(hidden.shape[0], -1, 2)
        points = network.point_coordinates.cumulative_to_metres(outputs, inputs["previous_waypoint"]).cpu()
        # The answer always holds max_horizon points: it has exactly T (IEAcc) only when T is that long.
        executed = horizons == points.shape[1]
        # Nothing is generated: TPR is 0, as for every method that writes no tokens.
        num_tokens = torch.zeros(len(horizons), dtype=torch.long)
        return TrajectoryPrediction(points[:, : int(horizons.max())], horizons, executed, num_tokens)


TRAJECTORY_MODES: dict[str, TrajectoryMode] = {m.name: m for m in (PointMode(), TextMode(), FixedMode())}


def trajectory_mode(name: str) -> TrajectoryMode:
    """The mode of a config's `trajectory_mode`."""
    if name not in TRAJECTORY_MODES:
        raise ValueError(f"trajectory_mode must be one of {tuple(TRAJECTORY_MODES)}, got {name!r}.")
    return TRAJECTORY_MODES[name]
