"""Vision features of frames already seen, so a frozen tower embeds each frame once across steps and epochs.

Keyed by the processed pixels themselves, not by dataset indices: the same clip frame reached from another
sample (clips overlap), another epoch or an evaluation re-prediction hits, and no key can go stale.
Only sound while the tower and projector are frozen; the policy clears it whenever they could change.
"""

import hashlib
from collections import OrderedDict
from collections.abc import Callable

import torch
from torch import Tensor


def mean_colour_frames(images: Tensor) -> Tensor:
    """(..., C, H, W) images, each replaced by its own mean colour per channel: the neutral camera that
    camera dropout trains on and the evaluation's camera-withheld input feeds."""
    mean = images.float().mean(dim=(-2, -1), keepdim=True).to(images.dtype)
    return mean.expand_as(images).contiguous()


class FrameFeatureCache:
    """Least-recently-used map from a frame's pixels to its (tokens, width) features."""

    def __init__(self, capacity: int):
        self.capacity = capacity
        self._features: OrderedDict[bytes, Tensor] = OrderedDict()
        self.hits = 0
        self.misses = 0

    def __len__(self) -> int:
        return len(self._features)

    def clear(self) -> None:
        self._features.clear()

    @staticmethod
    def _key(frame: Tensor) -> bytes:
        data = frame.detach().contiguous().cpu()
        return hashlib.blake2b(data.view(torch.uint8).numpy().tobytes(), digest_size=16).digest()

    def frame_features(self, pixels: Tensor, embed: Callable[[Tensor], Tensor]) -> Tensor:
        """(B, F, C, H, W) pixels -> (B, F, n, D), running `embed` ((M, 1, C, H, W) -> (M, 1, n, D)) on the
        frames not cached yet, one batch for all of them."""
        frames = pixels.flatten(0, 1)
        keys = [self._key(frame) for frame in frames]
        missing = list(dict.fromkeys(k for k in keys if k not in self._features))
        self.hits += len(keys) - len(missing)
        self.misses += len(missing)
        if missing:
            first = {k: i for i, k in reversed(list(enumerate(keys)))}
            with torch.no_grad():
                computed = embed(frames[[first[k] for k in missing]][:, None])[:, 0]
            for key, value in zip(missing, computed, strict=True):
                self._features[key] = value
        found = [self._features[k] for k in keys]
        for key in keys:
            self._features.move_to_end(key)
        while len(self._features) > self.capacity:
            self._features.popitem(last=False)
        return torch.stack(found).reshape(*pixels.shape[:2], *found[0].shape)
