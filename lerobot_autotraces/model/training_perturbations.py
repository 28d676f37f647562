"""What stage 2 perturbs in training, so that the answer depends on its context, not on the fed points only.

Under plain teacher forcing each answer point is predicted from the exact previous one, so the model learns
to continue it and ignores the history, the goal and the camera; at inference nothing exact is fed and the
first point falls back to the mean path (exposure bias; Bengio et al., "Scheduled Sampling", 2015).
"""

import torch
from torch import Tensor

from .frame_features import mean_colour_frames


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
