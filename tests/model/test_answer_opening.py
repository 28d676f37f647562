"""An answer that opens with the history's last waypoints fed again: inference decodes its first waypoint
from the state stage 2 trains it on."""

import pytest
import torch

from lerobot_autotraces.model.generation import point_answer_executed
from lerobot_autotraces.prompting.batch_keys import QUESTION_PREFIX
from tests.fixtures import build, inference_batch, raw_batch

HORIZON = 4


@pytest.mark.slow
def test_the_first_waypoint_is_decoded_at_the_fed_opening_and_the_rest_follow_it(sample_dataset_root):
    policy, pre, _, dataset = build(sample_dataset_root, answer_opening_waypoints=2, free_running_log_every=1)
    policy.train()
    loss, info = policy.forward(pre(raw_batch(dataset, [3, 9])))
    loss.backward()
    assert torch.isfinite(loss) and info["point_l2_free"] > 0
    policy.eval()
    question = policy._model_inputs(
        pre(inference_batch(dataset, [4, 12, 30], [HORIZON] * 3)), QUESTION_PREFIX
    )
    model = policy.model
    ids, eos = model.token_ids, model.tokenizer.eos_token_id
    # The question ends on the last history waypoint fed again.
    assert (question["input_ids"][:, -1] == ids.point).all() and question["point_input_mask"][:, -1].all()
    history = question["point_values"][:, -1]
    assert torch.equal(history, question["previous_waypoint"])
    answer = [ids.point] * HORIZON + [ids.end, eos]
    steps = iter(answer)

    def forced(hidden: torch.Tensor) -> torch.Tensor:
        out = torch.full((hidden.shape[0], len(model.tokenizer)), -1e9)
        out[:, next(steps)] = 0.0
        return out

    generated = model.decode_tokens(question, len(answer), logits=forced)
    first = torch.stack([points[0] for points in generated.points])
    expected = model.point_head(model.hidden_states(question)[:, -1])
    torch.testing.assert_close(first, expected, atol=1e-4, rtol=0)
    assert all(len(points) == HORIZON for points in generated.points)
    assert all(point_answer_executed(tokens, HORIZON, ids, eos, opened=True) for tokens in generated.tokens)
    assert not point_answer_executed(generated.tokens[0], HORIZON, ids, eos)  # no `<point_start>` written
