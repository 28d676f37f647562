"""Refuse non-finite inputs by name: a NaN that reaches the loss trains every weight into NaN silently."""

from __future__ import annotations

import torch
from torch import Tensor


class NonFiniteInputError(ValueError):
    """A value the policy would read or learn from is NaN or infinite."""


def _frame_ids(data: dict, row: int) -> str:
    """'frame 17 (episode 2)' from the batch's `index` / `episode_index`, or the batch row."""
    parts = []
    for key, label in (("index", "frame"), ("episode_index", "episode")):
        value = data.get(key)
        if isinstance(value, Tensor) and value.numel() > row:
            parts.append(f"{label} {int(value.flatten()[row])}")
    if not parts:
        return f"batch row {row}"
    return parts[0] + (f" ({parts[1]})" if len(parts) > 1 else "")


def check_finite(values: Tensor, key: str, data: dict, valid: Tensor | None = None) -> None:
    """Raise naming the first sample of `values` (B, ...) holding NaN / inf; `valid` masks (B, S) padding."""
    bad = ~torch.isfinite(values.float())
    if valid is not None:
        bad = bad & valid.reshape(*valid.shape, *([1] * (bad.dim() - valid.dim())))
    rows = bad.flatten(1).any(1).nonzero().flatten()
    if len(rows) == 0:
        return
    row = int(rows[0])
    bad_values = values[row][bad[row]].flatten()[:3].tolist()
    raise NonFiniteInputError(
        f"'{key}' of dataset {_frame_ids(data, row)} holds non-finite values {bad_values} "
        f"({len(rows)} of {values.shape[0]} samples in the batch): fix or drop those frames before "
        "training or evaluating on them."
    )
