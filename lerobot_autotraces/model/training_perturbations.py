"""What stage 2 perturbs in training, so that the answer depends on its context, not on the fed points only.

Under plain teacher forcing each answer point is predicted from the exact previous one, so the model learns
to continue it and ignores the history, the goal and the camera; at inference nothing exact is fed and the
first point falls back to the mean path (exposure bias; Bengio et al., "Scheduled Sampling", 2015).
"""

from typing import TYPE_CHECKING

import torch
from torch import Tensor

from .frame_features import mean_colour_frames

if TYPE_CHECKING:
    from .network import AutoTracesNetwork


def perturb_fed_points(
    inputs: dict[str, Tensor], noise_m: float, history_dropout: float
) -> dict[str, Tensor]:
    """Gaussian noise (m) on the fed answer points and, per sample, the history zeroed; targets stay exact."""
    if noise_m <= 0 and history_dropout <= 0:
        return inputs
    fed = inputs["point_input_mask"]
    values = inputs["point_values"].clone()
    answer = fed & inputs["point_times_known"][..., 1]
    if noise_m > 0:
        noise = torch.randn_like(values) * noise_m
        values = torch.where(answer[..., None], values + noise, values)
    if history_dropout > 0:
        history = fed & inputs["point_times_known"][..., 0] & ~inputs["point_times_known"][..., 1]
        dropped = torch.rand(values.shape[0], 1, device=values.device) < history_dropout
        values = torch.where((history & dropped)[..., None], torch.zeros_like(values), values)
    return {**inputs, "point_values": values}


@torch.no_grad()
def feed_own_predictions(
    network: "AutoTracesNetwork", inputs: dict[str, Tensor], rate: float, passes: int
) -> dict[str, Tensor]:
    """A `rate` of the fed answer points replaced by the network's own predictions of them.

    Each pass decodes every answer waypoint from the prefix fed so far (one forward, no gradient, as
    inference decodes it from its own points) and feeds its predictions at the chosen positions; the
    targets stay exact. Only answers whose waypoint k is fed right after the state that predicts it
    (`point` mode) are changed.
    """
    targets_at = inputs["target_mask"]
    if rate <= 0 or not bool(targets_at.any()):
        return inputs
    fed_next = torch.zeros_like(targets_at)
    fed_next[:, 1:] = targets_at[:, :-1]
    answer = inputs["point_input_mask"] & inputs["point_times_known"][..., 1]
    if not bool((answer | ~fed_next).all()):
        return inputs
    chosen = fed_next & (torch.rand(fed_next.shape, device=fed_next.device) < rate)
    if not bool(chosen.any()):
        return inputs
    rows = targets_at.nonzero()[:, 0]
    chosen_targets = chosen[fed_next]
    values = inputs["point_values"].clone()
    for _ in range(passes):
        fed = values[fed_next]
        hidden = network.hidden_states({**inputs, "point_values": values})
        predicted = network.waypoints_after(hidden[targets_at], fed, rows, inputs["previous_waypoint"])
        fed[chosen_targets] = predicted[chosen_targets].to(fed)
        values[fed_next] = fed
    return {**inputs, "point_values": values}


def drop_camera(batch: dict, video_key: str, rate: float) -> dict:
    """Some samples (a `rate` of them) see every frame as its own mean colour.

    With few recordings the frames identify the drive and the model recalls its path instead of reading
    the history and the goal; a sample without the scene must be answered from them.
    """
    video = batch.get(video_key)
    if rate <= 0 or video is None:
        return batch
    dropped = torch.rand(video.shape[0], device=video.device) < rate
    if not bool(dropped.any()):
        return batch
    shape = (-1,) + (1,) * (video.dim() - 1)
    withheld = torch.where(dropped.view(shape), mean_colour_frames(video), video)
    return {**batch, video_key: withheld}
