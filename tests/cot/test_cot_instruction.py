"""The two-step instruction, the strict answer parser, and the geometric backend's answers."""

import json

import numpy as np
import pytest

from lerobot_autotraces.cot.backends import GeometricBackend, GeometricConfig, Prompt
from lerobot_autotraces.cot.facts import trajectory_facts
from lerobot_autotraces.cot.instruction import SYSTEM, AnswerError, build_instruction, parse_answer
from lerobot_autotraces.cot.meta_actions import MetaActionConfig
from lerobot_autotraces.cot.samples import NavigationSample
from tests.fixtures import LEFT_TURN, STRAIGHT, navigation_sample

LABELS = ["S", "S", "L"]
VALID = {
    "environment": "A bench on the right.",
    "action": "Go straight, then turn left.",
    "meta_actions": "S S L",
}


def test_instruction_asks_environment_then_action_with_the_meta_actions_and_fixed_json():
    s = navigation_sample(LEFT_TURN)
    facts = trajectory_facts(s, MetaActionConfig())
    text = build_instruction(s.history, s.future, s.goal, 1.0, facts, ["camera frame now (t)", "sketch"], 1.0)
    assert text.index("Step 1, environment") < text.index("Step 2, action")
    assert "obstacles, people and free space" in text
    assert "Meta-actions, one per 1 m" in text and facts.meta_actions_text in text
    template = json.loads(text.splitlines()[-1])
    assert list(template) == ["environment", "action", "meta_actions"]
    assert template["meta_actions"] == facts.meta_actions_text
    assert text.startswith("Image 1: camera frame now (t)\nImage 2: sketch")


@pytest.mark.parametrize(
    "reply",
    [
        json.dumps(VALID),
        "```json\n" + json.dumps(VALID) + "\n```",
        "<think>The path bends left.</think>\n" + json.dumps(VALID),
        json.dumps({**VALID, "meta_actions": "s, s, l"}),
    ],
)
def test_parser_accepts_the_answer(reply):
    answer = parse_answer(reply, LABELS)
    assert answer.environment == VALID["environment"] and answer.meta_actions == "S S L"
    assert answer.rationale == (
        "Environment: A bench on the right.\nAction: Go straight, then turn left.\nMeta-actions: S S L"
    )


@pytest.mark.parametrize(
    ("reply", "reason"),
    [
        ("", "empty"),
        ("Sure! The robot turns left.", "not a JSON object"),
        ("Here: " + json.dumps(VALID), "not a JSON object"),
        (json.dumps([VALID]), "a list"),
        (json.dumps({k: v for k, v in VALID.items() if k != "action"}), "exactly the fields"),
        (json.dumps({**VALID, "extra": "x"}), "exactly the fields"),
        (json.dumps({**VALID, "environment": "  "}), "non-empty"),
        (json.dumps({**VALID, "action": 3}), "non-empty string"),
        (json.dumps({**VALID, "meta_actions": "S L"}), "meta_actions must be 'S S L'"),
        (json.dumps({**VALID, "action": "x" * 2000}), "longer than"),
    ],
)
def test_parser_rejects_with_a_reason(reply, reason):
    with pytest.raises(AnswerError, match=reason):
        parse_answer(reply, LABELS)


def _geometric(s: NavigationSample) -> dict:
    backend = GeometricBackend(GeometricConfig(), segment_m=1.0)
    facts = trajectory_facts(s, MetaActionConfig())
    reply = backend.complete(Prompt(SYSTEM, "", (), facts))
    answer = parse_answer(reply.text, facts.labels)
    assert reply.text == backend.complete(Prompt(SYSTEM, "", (), facts)).text  # deterministic
    return {"environment": answer.environment, "action": answer.action, "labels": facts.labels}


def test_geometric_backend_describes_straight_turning_detour_and_stopping():
    straight = _geometric(navigation_sample(STRAIGHT))
    assert set(straight["labels"]) == {"S"}
    assert straight["action"].startswith("Go straight for about 10 m at walking pace (1.0 m/s)")
    assert "looks free" in straight["environment"]

    left = _geometric(navigation_sample(LEFT_TURN))
    assert "L" in left["labels"] and "turn left" in left["action"]

    # Straight ahead at a goal 8 m ahead and 3 m to the right: a detour left of the direct line.
    detour = _geometric(navigation_sample(STRAIGHT[:8], goal=[8.0, -3.0]))
    assert (
        "free space lies to the left" in detour["environment"]
        and "left of the direct line" in detour["action"]
    )

    stopped = _geometric(navigation_sample(np.full((5, 2), 0.01)))
    assert stopped["action"] == "Stop and wait until the way is clear."
    assert _geometric(navigation_sample(np.zeros((0, 2))))["action"] == "Stop."
