"""The one prompt builder of training and inference: text, video metadata, `<point>` history and goal."""

from dataclasses import dataclass

import torch
from torch import Tensor
from transformers import PreTrainedTokenizerBase

from ..model.point_modules import answer_point_times
from ..model.tokenization import TrajectoryTokenIds
from .chat_format import LLAVA_NEXT_VIDEO_TEMPLATE, render_question
from .trajectory_modes import TrajectoryAnswer, TrajectoryMode, trajectory_mode

IGNORE_INDEX = -100
RATIONALE_REQUEST = "Describe the obstacles, people and free space, then the action the robot should take."


@dataclass
class EncodedPrompt:
    """One sample as token ids plus the waypoint values that replace `<point>` embeddings."""

    input_ids: list[int]
    # Next-token targets (IGNORE_INDEX where nothing is learned).
    labels: list[int]
    # (S, 2) waypoint fed as input embedding at positions where point_input_mask is set.
    point_values: Tensor
    point_input_mask: Tensor
    # (S, 2) time step (relative to t) and answer waypoints still to come of each fed waypoint.
    point_times: Tensor
    # (S, 2) which of the two apply (the goal has neither, a history waypoint no countdown).
    point_times_known: Tensor
    # (S, 2) waypoint the PointHead must decode from the hidden state at positions where target_mask is set.
    point_targets: Tensor
    target_mask: Tensor
    horizon: int
    # (2,) the robot's waypoint one step before t (the history's last), where constant velocity starts.
    previous_waypoint: Tensor


@dataclass
class PromptBuilder:
    """Builds AutoTraces prompts (paper Fig. 2/3); the trajectory mode writes the waypoints and the answer."""

    tokenizer: PreTrainedTokenizerBase
    token_ids: TrajectoryTokenIds
    video_token: str
    video_token_id: int
    # Number of `<video>` placeholders the clip occupies (features per frame x frames).
    video_tokens: int
    mode: TrajectoryMode
    video_frames: int
    video_fps: float
    waypoint_spacing_s: float
    max_horizon: int
    # Jinja chat template the question is rendered with (chat_format.video_chat_template).
    chat_template: str = LLAVA_NEXT_VIDEO_TEMPLATE
    decimals: int = 2
    # History and goal as the mode writes them (`point`) or as coordinates in text (`text`).
    context_waypoints: str = "point"
    # History waypoints the `point` answer opens with, fed again after `<point_start>`.
    answer_opening_waypoints: int = 0

    @property
    def feeds_context_points(self) -> bool:
        """Whether the history and the goal enter as `<point>` embeddings of the PointEncoder."""
        return self.mode.feeds_points and self.context_waypoints == "point"

    def _context_text(self, points: Tensor) -> str:
        writer = trajectory_mode("text") if self.context_waypoints == "text" else self.mode
        return writer.points_text(points, self.decimals)

    def _question(self, task: str, history: Tensor, goal: Tensor, request: str) -> str:
        history_text = self._context_text(history)
        goal_text = self._context_text(goal[None])
        text = (
            f"{task}\n"
            f"The video has {self.video_frames} frames at {self.video_fps:g} fps and ends now.\n"
            f"Past {len(history)} waypoints (metres, x forward, y left): {history_text}\n"
            f"Goal: {goal_text}\n{request}"
        )
        return render_question(self.tokenizer, self.chat_template, text)

    def trajectory_request(self, horizon: int) -> str:
        return f"Predict the next {horizon} waypoints, one every {self.waypoint_spacing_s:g} s."

    def _tokens(self, text: str, *, add_special_tokens: bool = False) -> list[int]:
        return self.tokenizer(text, add_special_tokens=add_special_tokens)["input_ids"]

    def _prompt_ids(self, text: str) -> list[int]:
        ids = self._tokens(text, add_special_tokens=True)
        if ids.count(self.video_token_id) != 1:
            raise ValueError(f"The tokenizer did not keep '{self.video_token}' as one token.")
        at = ids.index(self.video_token_id)
        return ids[:at] + [self.video_token_id] * self.video_tokens + ids[at + 1 :]

    def _answer(
        self, history: Tensor, future: Tensor | None, rationale: str | None, stage: int
    ) -> TrajectoryAnswer | None:
        """Stage 1's rationale, or the trajectory mode's answer for `future`; None where nothing follows."""
        eos = self.tokenizer.eos_token_id
        if stage == 1:
            if rationale is None:
                return None
            return TrajectoryAnswer(self._tokens(" " + rationale.strip()) + [eos])
        opening = history[len(history) - self.answer_opening_waypoints :]
        return self.mode.answer(
            future, self.max_horizon, self.token_ids, self._tokens, eos, self.decimals, opening
        )

    def encode(
        self,
        history: Tensor,
        goal: Tensor,
        task: str,
        horizon: int,
        future: Tensor | None = None,
        rationale: str | None = None,
        stage: int = 2,
    ) -> EncodedPrompt:
        """Encode one sample; with `future` (T, 2) or `rationale` the answer follows (teacher forcing)."""
        if stage == 1:
            request = RATIONALE_REQUEST
        else:
            request = self.trajectory_request(self.mode.requested_horizon(horizon, self.max_horizon))
        prompt = self._prompt_ids(self._question(task, history, goal, request))
        known_points = [*history, goal] if self.feeds_context_points else []
        trajectory = self._answer(history, future, rationale, stage) or TrajectoryAnswer([])
        prompt = prompt + trajectory.opening_ids
        answer = trajectory.ids
        input_ids = prompt + answer
        length = len(input_ids)
        learn_answer = stage == 1 or self.mode.learns_answer_tokens
        labels = [IGNORE_INDEX] * len(prompt) + (answer if learn_answer else [IGNORE_INDEX] * len(answer))
        point_positions = [i for i, tok in enumerate(input_ids) if tok == self.token_ids.point]
        point_values = torch.zeros(length, 2)
        point_input_mask = torch.zeros(length, dtype=torch.bool)
        point_targets = torch.zeros(length, 2)
        target_mask = torch.zeros(length, dtype=torch.bool)
        times, times_known = self._point_times(
            len(history), len(trajectory.fed_points) - trajectory.reprised_points, trajectory.reprised_points
        )
        if not known_points:  # only the answer's points are fed
            times, times_known = times[len(history) + 1 :], times_known[len(history) + 1 :]
        point_times = torch.zeros(length, 2)
        point_times_known = torch.zeros(length, 2, dtype=torch.bool)
        fed = known_points + trajectory.fed_points
        for j, (position, value) in enumerate(zip(point_positions, fed, strict=False)):
            point_values[position] = value
            point_input_mask[position] = True
            point_times[position] = times[j]
            point_times_known[position] = times_known[j]
        answer_positions = point_positions[len(known_points) + trajectory.reprised_points :]
        for position, value in zip(answer_positions, trajectory.targets, strict=False):
            point_targets[position + trajectory.target_offset] = value
            target_mask[position + trajectory.target_offset] = True
        return EncodedPrompt(
            input_ids,
            labels,
            point_values,
            point_input_mask,
            point_times,
            point_times_known,
            point_targets,
            target_mask,
            horizon,
            history[-1].clone(),
        )

    @staticmethod
    def _point_times(history: int, answer: int, reprised: int) -> tuple[Tensor, Tensor]:
        """Timing of the fed waypoints in prompt order: history (t-L..t-1), goal, the answer's opening (the
        history's last `reprised` again), answer."""
        steps = torch.arange(-history, 0, dtype=torch.float)
        history_times = torch.stack([steps, torch.zeros(history)], dim=-1)
        history_known = torch.tensor([[True, False]]).expand(history, 2)
        answer_times, answer_known = answer_point_times(
            torch.arange(1, answer + 1), torch.full((answer,), answer)
        )
        opening = slice(history - reprised, history)
        times = torch.cat([history_times, torch.zeros(1, 2), history_times[opening], answer_times])
        known = torch.cat(
            [history_known, torch.zeros(1, 2, dtype=torch.bool), history_known[opening], answer_known]
        )
        return times, known

    def collate(self, samples: list[EncodedPrompt]) -> dict[str, Tensor]:
        """Left-pad a batch so every sample's last prompt token sits at the same position."""
        length = max(len(s.input_ids) for s in samples)
        pad_id = self.tokenizer.pad_token_id
        if pad_id is None:
            pad_id = self.tokenizer.eos_token_id
        batch = {
            "input_ids": torch.full((len(samples), length), pad_id, dtype=torch.long),
            "attention_mask": torch.zeros(len(samples), length, dtype=torch.long),
            "labels": torch.full((len(samples), length), IGNORE_INDEX, dtype=torch.long),
            "point_values": torch.zeros(len(samples), length, 2),
            "point_input_mask": torch.zeros(len(samples), length, dtype=torch.bool),
            "point_times": torch.zeros(len(samples), length, 2),
            "point_times_known": torch.zeros(len(samples), length, 2, dtype=torch.bool),
            "point_targets": torch.zeros(len(samples), length, 2),
            "target_mask": torch.zeros(len(samples), length, dtype=torch.bool),
            "horizon": torch.tensor([s.horizon for s in samples], dtype=torch.long),
            "previous_waypoint": torch.stack([s.previous_waypoint for s in samples]).float(),
        }
        for row, s in enumerate(samples):
            start = length - len(s.input_ids)
            batch["input_ids"][row, start:] = torch.tensor(s.input_ids)
            batch["attention_mask"][row, start:] = 1
            batch["labels"][row, start:] = torch.tensor(s.labels)
            batch["point_values"][row, start:] = s.point_values
            batch["point_input_mask"][row, start:] = s.point_input_mask
            batch["point_times"][row, start:] = s.point_times
            batch["point_times_known"][row, start:] = s.point_times_known
            batch["point_targets"][row, start:] = s.point_targets
            batch["target_mask"][row, start:] = s.target_mask
        return batch
