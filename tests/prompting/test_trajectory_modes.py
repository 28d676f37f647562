"""What each trajectory mode writes into a prompt and what stage 2 learns from it."""

import pytest
import torch

from lerobot_autotraces.processor_autotraces import make_prompt_step
from lerobot_autotraces.prompting.prompt import IGNORE_INDEX
from lerobot_autotraces.prompting.text_trajectory import format_trajectory
from tests.fixtures import tiny_config

HISTORY = torch.tensor([[-0.8, 0.0], [-0.4, 0.05]])
GOAL = torch.tensor([6.0, -1.5])
FUTURE = torch.tensor([[0.4, 0.0], [0.8, 0.1], [1.2, 0.25]])


def _builder(mode: str, **overrides):
    config = tiny_config(trajectory_mode=mode, history_length=len(HISTORY), **overrides)
    return make_prompt_step(config).builder


def _positions(encoded, token_id):
    return [i for i, tok in enumerate(encoded.input_ids) if tok == token_id]


def test_point_answers_feed_each_waypoint_and_learn_it_one_step_early():
    builder = _builder("point")
    ids = builder.token_ids
    encoded = builder.encode(HISTORY, GOAL, "go", len(FUTURE), future=FUTURE)
    learned = [tok for tok in encoded.labels if tok != IGNORE_INDEX]
    assert learned == [ids.start] + [ids.point] * 3 + [ids.end, builder.tokenizer.eos_token_id]
    points = _positions(encoded, ids.point)
    assert len(points) == len(HISTORY) + 1 + len(FUTURE)  # history, goal, answer
    assert encoded.point_input_mask[points].all()
    fed = encoded.point_values[points]
    assert torch.equal(fed, torch.cat([HISTORY, GOAL[None], FUTURE]))
    answer = points[len(HISTORY) + 1 :]
    assert encoded.target_mask.nonzero().flatten().tolist() == [p - 1 for p in answer]
    assert torch.equal(encoded.point_targets[encoded.target_mask], FUTURE)


def test_a_text_context_writes_history_and_goal_as_coordinates_and_feeds_only_the_answer():
    builder = _builder("point", context_waypoints="text")
    ids = builder.token_ids
    encoded = builder.encode(HISTORY, GOAL, "go", len(FUTURE), future=FUTURE)
    question = builder.tokenizer.decode(encoded.input_ids)
    assert "(-0.80, 0.00), (-0.40, 0.05)" in question and "Goal: (6.00, -1.50)" in question
    points = _positions(encoded, ids.point)
    assert len(points) == len(FUTURE)  # the answer's only
    assert torch.equal(encoded.point_values[points], FUTURE)
    assert encoded.point_input_mask.nonzero().flatten().tolist() == points
    # Each fed answer point keeps its own step and countdown, as with a `<point>` context.
    steps = torch.arange(1, len(FUTURE) + 1, dtype=torch.float)
    assert torch.equal(encoded.point_times[points], torch.stack([steps, len(FUTURE) - steps], dim=-1))
    assert encoded.point_times_known[points].all()
    assert encoded.target_mask.nonzero().flatten().tolist() == [p - 1 for p in points]


def test_an_answer_opening_feeds_the_last_history_waypoints_again_and_decodes_the_first_from_them():
    builder = _builder("point", answer_opening_waypoints=2)
    ids = builder.token_ids
    question = builder.encode(HISTORY, GOAL, "go", len(FUTURE))
    example = builder.encode(HISTORY, GOAL, "go", len(FUTURE), future=FUTURE)
    # Inference writes the opening too: the question is the example's prefix, with the same fed values and
    # times, so the state the first waypoint is decoded from is the one stage 2 trains.
    opening = len(question.input_ids)
    assert question.input_ids[-3:] == [ids.start, ids.point, ids.point]
    assert example.input_ids[:opening] == question.input_ids
    for name in ("point_values", "point_input_mask", "point_times", "point_times_known"):
        assert torch.equal(getattr(example, name)[:opening], getattr(question, name)), name
    learned = [tok for tok in example.labels if tok != IGNORE_INDEX]
    assert learned == [ids.point] * 3 + [ids.end, builder.tokenizer.eos_token_id]
    points = _positions(example, ids.point)
    fed = example.point_values[points]
    assert torch.equal(fed, torch.cat([HISTORY, GOAL[None], HISTORY, FUTURE]))
    # The opening is timed as the history it repeats; the answer keeps its own steps and countdown.
    reprised = points[len(HISTORY) + 1 : len(HISTORY) + 3]
    assert torch.equal(example.point_times[reprised], example.point_times[points[: len(HISTORY)]])
    answer = points[len(HISTORY) + 3 :]
    steps = torch.arange(1, len(FUTURE) + 1, dtype=torch.float)
    assert torch.equal(example.point_times[answer], torch.stack([steps, len(FUTURE) - steps], dim=-1))
    # The first waypoint is learned at the last fed opening point, every later one at the point before it.
    assert example.target_mask.nonzero().flatten().tolist() == [opening - 1] + answer[:-1]
    assert torch.equal(example.point_targets[example.target_mask], FUTURE)


@pytest.mark.parametrize(
    ("overrides", "named"), [({"trajectory_mode": "text"}, "'text'"), ({}, "history_length=2")]
)
def test_an_opening_the_answer_cannot_have_is_refused(overrides, named):
    with pytest.raises(ValueError, match=named):
        tiny_config(
            **{"history_length": 2, "answer_opening_waypoints": 3 if not overrides else 1, **overrides}
        )


def test_an_unknown_context_format_is_refused():
    refusal = r"context_waypoints must be one of \('point', 'text'\), got 'digits'"
    with pytest.raises(ValueError, match=refusal):
        tiny_config(context_waypoints="digits")


def test_text_answers_are_written_coordinates_with_no_point_token():
    builder = _builder("text")
    encoded = builder.encode(HISTORY, GOAL, "go", len(FUTURE), future=FUTURE)
    assert not _positions(encoded, builder.token_ids.point)
    assert not encoded.target_mask.any() and not encoded.point_input_mask.any()
    learned = [tok for tok in encoded.labels if tok != IGNORE_INDEX]
    assert builder.tokenizer.decode(learned, skip_special_tokens=True).strip() == format_trajectory(FUTURE, 2)
    question = builder.tokenizer.decode(encoded.input_ids)
    assert "(-0.80, 0.00), (-0.40, 0.05)" in question and "Goal: (6.00, -1.50)" in question


def test_fixed_answers_are_placeholders_read_in_one_pass():
    builder = _builder("fixed")
    ids = builder.token_ids
    longest = builder.max_horizon
    question = builder.encode(HISTORY, GOAL, "go", 3)
    example = builder.encode(HISTORY, GOAL, "go", 3, future=FUTURE)
    # The question already ends with max_horizon placeholders, whatever T is asked: inference reads them.
    assert question.input_ids == example.input_ids
    assert question.input_ids[-longest - 2 :] == [ids.start] + [ids.point] * longest + [ids.end]
    assert f"next {longest} waypoints" in builder.tokenizer.decode(question.input_ids)
    assert all(tok == IGNORE_INDEX for tok in example.labels)  # no token is learned
    placeholders = _positions(example, ids.point)[len(HISTORY) + 1 :]
    assert not example.point_input_mask[placeholders].any()  # nothing is fed back
    assert example.target_mask.nonzero().flatten().tolist() == placeholders[: len(FUTURE)]
    assert torch.equal(example.point_targets[example.target_mask], FUTURE)


def test_an_unknown_mode_is_refused_with_the_known_ones():
    with pytest.raises(ValueError, match=r"one of \('point', 'text', 'fixed'\), got 'points'"):
        tiny_config(trajectory_mode="points")
