"""The past frames a live policy's video needs, for loops that send one observation per step."""

from collections import deque

import torch
from torch import Tensor


class FrameBuffer:
    """Keeps the last (frames - 1) * stride + 1 frames and returns the clip a dataset sample would hold.

    A dataset sample's clip is the frames t - (F-1)s, ..., t - s, t, with indices before the episode's
    start clamped to its first frame; until enough frames have arrived the first one is repeated the same
    way, so a live loop sees exactly what training saw.
    """

    def __init__(self, frames: int, stride: int) -> None:
        self.frames = frames
        self.stride = stride
        self._seen: deque[Tensor] = deque(maxlen=(frames - 1) * stride + 1)

    def __len__(self) -> int:
        return len(self._seen)

    def clear(self) -> None:
        self._seen.clear()

    def push(self, frame: Tensor) -> Tensor:
        """Add the current (B, C, H, W) frame; return the (B, frames, C, H, W) clip ending at it."""
        if self._seen and self._seen[-1].shape != frame.shape:
            raise ValueError(
                f"A frame of shape {tuple(frame.shape)} follows frames of shape {tuple(self._seen[-1].shape)}"
                ": call policy.reset() when a new episode (or another batch of environments) starts."
            )
        self._seen.append(frame)
        last = len(self._seen) - 1
        offsets = range((self.frames - 1) * self.stride, -1, -self.stride)
        return torch.stack([self._seen[max(last - offset, 0)] for offset in offsets], dim=1)
