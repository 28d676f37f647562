"""The two-step CoT instruction (paper 3.3) and the strict reader of its JSON answer.

Step 1 is the environment (obstacles, people, free space), step 2 the executable action, which must
agree with the meta-actions; the answer is one JSON object with exactly the fields of `Answer`. The
rationale stored in the dataset is `Answer.rationale`: what stage 1 teaches the policy to write.
"""

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .facts import TrajectoryFacts
from .meta_actions import LEFT, RIGHT, STRAIGHT

ANSWER_FIELDS = ("environment", "action", "meta_actions")
# Longest accepted field, characters: a runaway generation is rejected, not stored.
MAX_FIELD_CHARS = 1500

SYSTEM = (
    "You annotate data of a mobile robot that navigates among people. For one moment of a recording you "
    "get the camera view and the robot's trajectory, and you explain, as the robot's own reasoning, what "
    "it sees and what it does next. Answer with one JSON object only."
)


class AnswerError(ValueError):
    """The reply is not an acceptable answer; the message says why (it is fed back in the re-prompt)."""


@dataclass(frozen=True)
class Answer:
    environment: str
    action: str
    meta_actions: str

    @property
    def rationale(self) -> str:
        return f"Environment: {self.environment}\nAction: {self.action}\nMeta-actions: {self.meta_actions}"


def _points(points: np.ndarray) -> str:
    return ", ".join(f"({x:.2f}, {y:.2f})" for x, y in np.asarray(points).reshape(-1, 2)) or "none"


def _side(value: float) -> str:
    return "left" if value > 0 else "right"


def answer_template(labels: Sequence[str]) -> str:
    return json.dumps({"environment": "<step 1>", "action": "<step 2>", "meta_actions": " ".join(labels)})


def build_instruction(
    history: np.ndarray,
    future: np.ndarray,
    goal: np.ndarray,
    spacing_s: float,
    facts: TrajectoryFacts,
    image_captions: Sequence[str],
    segment_m: float,
) -> str:
    """The user text; the images come with it in the order of `image_captions`."""
    pictures = "\n".join(f"Image {i + 1}: {caption}" for i, caption in enumerate(image_captions))
    goal_side = "straight ahead" if abs(goal[1]) < 0.25 else f"{abs(goal[1]):.1f} m to the {_side(goal[1])}"
    off_line = abs(facts.deviation_m)
    detour = (
        f"up to {off_line:.1f} m to the {_side(facts.deviation_m)} of the straight line to the goal"
        if off_line >= 0.05
        else "on the straight line to the goal"
    )
    heading = facts.heading_change_deg
    turned = (
        f"turned {abs(heading):.0f} degrees {_side(heading)}" if abs(heading) >= 5 else "facing the same way"
    )
    return (
        f"{pictures}\n\n"
        f"Robot frame: x forward, y left, metres; the robot is at (0.00, 0.00) facing +x; one waypoint "
        f"every {spacing_s:g} s.\n"
        f"Past waypoints, oldest first (red): {_points(history)}\n"
        f"Goal: {_points(goal)}, {facts.goal_distance_m:.1f} m away, {goal_side}.\n"
        f"Ground-truth future waypoints (blue): {_points(future)}\n"
        f"Over the next {facts.horizon_s:g} s the robot drives {facts.path_length_m:.1f} m "
        f"(mean speed {facts.speed_mps:.2f} m/s), {detour}, and ends {turned}.\n"
        f"Meta-actions, one per {segment_m:g} m of future path from the path's curvature "
        f"({STRAIGHT} straight, {LEFT} left, {RIGHT} right): {facts.meta_actions_text} "
        f"(run-length {facts.run_length}).\n\n"
        "Reason in two steps.\n"
        "Step 1, environment: the obstacles, people and free space in the camera view that matter for the "
        "robot's next seconds, and where they are relative to the robot.\n"
        "Step 2, action: the action the robot executes (go straight, turn left or right, slow down, stop, "
        "keep its distance, ...) and why, consistent with the meta-actions and the environment.\n"
        "Write both as the robot's own reasoning from what it sees; do not mention the drawings, colours, "
        "letters, ground truth or waypoint numbers.\n"
        "Reply with only this JSON object, meta_actions copied exactly:\n"
        f"{answer_template(facts.labels)}"
    )


def reprompt(reason: str, labels: Sequence[str]) -> str:
    return (
        f"Your reply was not accepted: {reason}. Reply again with only the JSON object, no other text:\n"
        f"{answer_template(labels)}"
    )


_FENCE = re.compile(r"^```(?:json)?\s*\n?(.*?)\n?```$", re.DOTALL)
# A reasoning model's leading <think>...</think> block is not part of its answer.
_THINK = re.compile(r"^<think>.*?</think>", re.DOTALL)


def parse_answer(text: str, labels: Sequence[str]) -> Answer:
    """The answer in `text`, or AnswerError: one JSON object (a ```json fence around it and a leading
    <think> block are allowed), exactly the fields of `Answer`, non-empty strings, and meta_actions
    equal to `labels`."""
    body = _THINK.sub("", text.strip()).strip()
    fenced = _FENCE.match(body)
    body = fenced.group(1).strip() if fenced else body
    if not body:
        raise AnswerError("the reply is empty")
    try:
        value = json.loads(body)
    except json.JSONDecodeError as error:
        raise AnswerError(f"the reply is not a JSON object ({error.msg} at character {error.pos})") from None
    if not isinstance(value, dict):
        raise AnswerError(f"the reply is JSON but a {type(value).__name__}, not an object")
    if set(value) != set(ANSWER_FIELDS):
        raise AnswerError(
            f"the object must have exactly the fields {list(ANSWER_FIELDS)}, got {sorted(value)}"
        )
    for name in ANSWER_FIELDS:
        if not isinstance(value[name], str) or not value[name].strip():
            raise AnswerError(f"field {name!r} must be a non-empty string")
        if len(value[name]) > MAX_FIELD_CHARS:
            raise AnswerError(f"field {name!r} is longer than {MAX_FIELD_CHARS} characters")
    given = re.split(r"[\s,]+", value["meta_actions"].strip().upper())
    if given != list(labels):
        raise AnswerError(f"meta_actions must be {' '.join(labels)!r}, got {value['meta_actions']!r}")
    return Answer(value["environment"].strip(), value["action"].strip(), " ".join(labels))
