"""Greedy KV-cached decoding in which every generated `<point>` feeds PointEncoder(PointHead(h)) back."""

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

from .point_modules import answer_point_times
from .tokenization import TrajectoryTokenIds


@dataclass
class GeneratedSequences:
    """Raw decoding result: per-sample token ids and the waypoint decoded at each `<point>`."""

    tokens: list[list[int]]
    points: list[list[Tensor]]
    # Whether the sample stopped on end-of-sequence (not on the length cap).
    stopped: list[bool]


@dataclass
class TrajectoryPrediction:
    """What the policy predicted for a batch."""

    # (B, T_max, 2) waypoints in the robot frame at t; sample i is valid up to horizons[i].
    waypoints: Tensor
    horizons: Tensor
    # Exactly T points in a well-formed answer that ended on end-of-sequence.
    executed: Tensor
    # Tokens generated per response, end-of-sequence included.
    num_tokens: Tensor
    texts: list[str] | None = None


@torch.no_grad()
def generate(
    *,
    decode: Callable,
    logits: Callable[[Tensor], Tensor],
    embed: Callable[[Tensor], Tensor],
    point_encoder: Callable[[Tensor, Tensor, Tensor], Tensor],
    point_head: Callable[[Tensor, Tensor, Tensor], Tensor],
    inputs_embeds: Tensor,
    attention_mask: Tensor,
    horizons: Tensor,
    previous_waypoint: Tensor,
    token_ids: TrajectoryTokenIds,
    eos_token_id: int,
    banned_token_ids: list[int],
    max_new_tokens: int,
    allow_points: bool = True,
) -> GeneratedSequences:
    """Prefill once on a left-padded batch, then one cached step per token until EOS or the cap.

    `horizons` are the requested T per sample: each fed-back point carries its step and countdown.
    `point_head(hidden, previous, before_previous)` gives a waypoint in metres from the hidden state and
    the sample's two answer waypoints before it (before the first: the origin and `previous_waypoint`, the
    robot's waypoint at t-1); `point_encoder` reads metres.
    """
    batch_size = inputs_embeds.shape[0]
    device = inputs_embeds.device
    position_ids = (attention_mask.cumsum(-1) - 1).clamp(min=0)
    hidden, cache = decode(inputs_embeds, attention_mask, position_ids, past_key_values=None, use_cache=True)
    last_hidden = hidden[:, -1]
    next_position = position_ids[:, -1:] + 1
    banned = list(banned_token_ids) + ([] if allow_points else token_ids.as_list())

    # Everything stays on the device until the loop ends: one host read per step (have all stopped?).
    step_tokens = torch.zeros(batch_size, max_new_tokens, dtype=torch.long, device=device)
    step_points = torch.zeros(batch_size, max_new_tokens, 2, device=device)
    step_alive = torch.zeros(batch_size, max_new_tokens, dtype=torch.bool, device=device)
    finished = torch.zeros(batch_size, dtype=torch.bool, device=device)
    horizons = horizons.to(device)
    points_so_far = torch.zeros(batch_size, dtype=torch.long, device=device)
    previous = torch.zeros(batch_size, 2, device=device)
    before_previous = previous_waypoint.to(previous)
    steps = 0
    for step in range(max_new_tokens):
        step_logits = logits(last_hidden).float()
        if banned:
            step_logits[:, banned] = float("-inf")
        next_token = step_logits.argmax(dim=-1)
        step_tokens[:, step], step_alive[:, step] = next_token, ~finished
        steps = step + 1
        if allow_points:  # the head runs for the whole batch: cheaper than asking the host who needs it
            is_point = (next_token == token_ids.point) & ~finished
            xy = point_head(last_hidden, previous, before_previous).to(previous)
            step_points[:, step] = xy
        finished = finished | (next_token == eos_token_id)
        if bool(finished.all()):
            break
        step_embeds = embed(next_token[:, None])
        if allow_points:
            before_previous = torch.where(is_point[:, None], previous, before_previous)
            previous = torch.where(is_point[:, None], xy, previous)
            points_so_far = points_so_far + is_point.long()
            times, known = answer_point_times(points_so_far, horizons)
            encoded = point_encoder(xy, times, known)[:, None].to(step_embeds)
            step_embeds = torch.where(is_point[:, None, None], encoded, step_embeds)
        attention_mask = torch.cat([attention_mask, attention_mask.new_ones(batch_size, 1)], dim=1)
        hidden, cache = decode(
            step_embeds, attention_mask, next_position, past_key_values=cache, use_cache=True
        )
        last_hidden = hidden[:, -1]
        next_position = next_position + 1
    return _sequences(
        step_tokens[:, :steps], step_points[:, :steps], step_alive[:, :steps], token_ids, eos_token_id
    )


def _sequences(
    step_tokens: Tensor, step_points: Tensor, step_alive: Tensor, token_ids: TrajectoryTokenIds, eos: int
) -> GeneratedSequences:
    """Per sample, the tokens it generated before it stopped and the waypoint of each of its `<point>`s."""
    step_tokens, step_points, step_alive = step_tokens.cpu(), step_points.float().cpu(), step_alive.cpu()
    tokens, points = [], []
    for sample_tokens, sample_points, alive in zip(step_tokens, step_points, step_alive, strict=True):
        kept = sample_tokens[alive]
        tokens.append(kept.tolist())
        points.append(list(sample_points[alive][kept == token_ids.point]))
    stopped = [bool(seq) and seq[-1] == eos for seq in tokens]
    return GeneratedSequences(tokens=tokens, points=points, stopped=stopped)


def hold_last(points: list[Tensor], horizon: int) -> Tensor:
    """Exactly `horizon` waypoints: truncate, or repeat the last one (the origin when there is none)."""
    out = torch.zeros(horizon, 2)
    kept = points[:horizon]
    if kept:
        out[: len(kept)] = torch.stack(kept)
        out[len(kept) :] = out[len(kept) - 1]
    return out


def point_answer_executed(
    tokens: list[int], horizon: int, token_ids: TrajectoryTokenIds, eos: int, opened: bool = False
) -> bool:
    """Well formed means exactly `<point_start> <point>*T <point_end> EOS`, without the `<point_start>`
    where the question already `opened` the answer."""
    start = [] if opened else [token_ids.start]
    return tokens == start + [token_ids.point] * horizon + [token_ids.end, eos]
