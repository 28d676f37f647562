"""Input sensitivity: how far a method's predictions move when one of its inputs is withheld.

A policy that writes one trajectory whatever it sees scores a plausible L2 and says nothing about the
scene; re-predicting the same samples with the camera, the history or the goal replaced by a neutral value
shows at once which inputs it reads. The withholding is applied to the batch the predictor receives (the
dataset's observations, before any policy preprocessor), identically for every method:

- camera: every frame of every camera key replaced by its own mean colour (per channel);
- history: the past waypoints of `observation.state` set to zero (the robot standing still at the origin);
- goal: the goal of `observation.state` set to one neutral value, the mean goal over the measured samples.

A method that cannot read an input moves 0 m for it, which is the measurement, not an assumption.
"""

from collections.abc import Callable, Iterable
from typing import Any

import numpy as np
import torch

from ..dataset_contract import STATE_KEY
from ..model.frame_features import mean_colour_frames
from .metrics import sample_errors
from .predictors import HorizonPrediction, Predictor

WITHHELD_INPUTS = ("camera", "history", "goal")
# Torch seed of every sensitivity prediction, normal and withheld alike (the same noise for a sampler).
SENSITIVITY_SEED = 0
NEUTRAL = {
    "camera": "every frame replaced by its own mean colour (per channel)",
    "history": "past waypoints of observation.state set to 0 (standing still at the origin)",
    "goal": "goal of observation.state set to the mean goal over the measured samples",
}


def camera_keys(features: dict[str, dict]) -> list[str]:
    """The dataset's camera features (`observation.*` stored as images or video)."""
    return [
        key
        for key, feature in features.items()
        if key.startswith("observation.") and feature.get("dtype") in ("image", "video")
    ]


def withhold(
    observation: dict[str, Any],
    part: str,
    history_length: int,
    cameras: Iterable[str],
    neutral_goal: np.ndarray | torch.Tensor,
) -> dict[str, Any]:
    """A copy of `observation` with input `part` (camera, history or goal) replaced by its neutral value.

    Images are (..., C, H, W) and `observation.state` (..., 2L+2), past waypoints first then the goal
    (dataset contract); every stacked frame of a window is withheld alike. The input is left untouched.
    """
    if part not in WITHHELD_INPUTS:
        raise ValueError(f"unknown input {part!r}; choose one of {WITHHELD_INPUTS}.")
    out = dict(observation)
    if part == "camera":
        for key in cameras:
            if key in out:
                out[key] = mean_colour_frames(out[key])
        return out
    state = out[STATE_KEY].clone()
    if part == "history":
        state[..., : 2 * history_length] = 0.0
    else:
        goal = torch.as_tensor(np.asarray(neutral_goal), dtype=state.dtype, device=state.device)
        state[..., 2 * history_length : 2 * history_length + 2] = goal
    out[STATE_KEY] = state
    return out


def applicable_inputs(observation: dict[str, Any], history_length: int, cameras: Iterable[str]) -> list[str]:
    """The inputs a batch has to withhold: no camera key, or L = 0, leaves that input out (n/a)."""
    return inputs_to_withhold(history_length, any(key in observation for key in cameras))


def inputs_to_withhold(history_length: int, has_camera: bool) -> list[str]:
    """The withheld inputs of data with `history_length` past waypoints, with or without a camera."""
    parts = []
    if has_camera:
        parts.append("camera")
    if history_length > 0:
        parts.append("history")
    parts.append("goal")
    return parts


def _seeded_predict(
    predictor: Predictor, observation: dict, horizons: list[int], seed: int
) -> dict[int, HorizonPrediction]:
    """One prediction under a fixed seed, so a sampling method (Diffusion) draws the same noise each time
    and only the withheld input differs; the caller's random state is restored afterwards."""
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        return predictor.predict(observation, horizons)


class SensitivityAccumulator:
    """Per horizon: the normal prediction's L2 and, per withheld input, the displacement and L2."""

    def __init__(self, horizons: list[int]):
        self.horizons = list(horizons)
        self.samples = 0
        self.applicable: set[str] = set()
        self.l2: dict[int, list[np.ndarray]] = {h: [] for h in self.horizons}
        self.moved: dict[tuple[str, int], list[np.ndarray]] = {}
        self.withheld_l2: dict[tuple[str, int], list[np.ndarray]] = {}

    def add(
        self,
        normal: dict[int, HorizonPrediction],
        withheld: dict[str, dict[int, HorizonPrediction]],
        truth: np.ndarray,
        valid: np.ndarray,
    ) -> None:
        """normal / withheld[part]: predictions per horizon of one batch; truth (B, T_max, 2); valid (B,)."""
        self.samples += truth.shape[0]
        for h in self.horizons:
            full = valid >= h
            self.l2[h].append(sample_errors(normal[h].waypoints, truth, h)["L2"][full])
            for part, predictions in withheld.items():
                self.applicable.add(part)
                moved = np.linalg.norm(predictions[h].waypoints - normal[h].waypoints, axis=-1).mean(axis=1)
                self.moved.setdefault((part, h), []).append(moved)
                errors = sample_errors(predictions[h].waypoints, truth, h)["L2"][full]
                self.withheld_l2.setdefault((part, h), []).append(errors)

    def summary(self) -> dict[str, dict[str, Any]]:
        """{"5": {"n", "n_L2", "L2", "camera": {"displacement", "L2"} or None, "history", "goal"}, ...}."""

        def mean(chunks: list[np.ndarray]) -> float | None:
            values = np.concatenate(chunks) if chunks else np.zeros(0)
            return float(values.mean()) if values.size else None

        result = {}
        for h in self.horizons:
            row: dict[str, Any] = {
                "n": self.samples,
                "n_L2": int(sum(c.size for c in self.l2[h])),
                "L2": mean(self.l2[h]),
            }
            for part in WITHHELD_INPUTS:
                row[part] = (
                    {
                        "displacement": mean(self.moved[(part, h)]),
                        "L2": mean(self.withheld_l2[(part, h)]),
                    }
                    if part in self.applicable
                    else None
                )
            result[str(h)] = row
        return result


def concatenate_batches(observations: list[dict[str, Any]]) -> dict[str, Any]:
    """One batch holding the batches `observations` one after another (tensors concatenated, lists joined)."""
    stacked: dict[str, Any] = {}
    for key, first in observations[0].items():
        values = [observation[key] for observation in observations]
        if isinstance(first, torch.Tensor):
            stacked[key] = torch.cat(values)
        elif isinstance(first, list | tuple):
            stacked[key] = [item for value in values for item in value]
        elif first is None:
            stacked[key] = None
        else:
            raise TypeError(f"cannot stack observation {key!r} of type {type(first).__name__}")
    return stacked


def split_predictions(
    predictions: dict[int, HorizonPrediction], parts: int
) -> list[dict[int, HorizonPrediction]]:
    """The per-horizon predictions of a stacked batch, cut back into its `parts` equal batches."""
    cut = {
        h: [np.split(np.asarray(getattr(p, field)), parts) for field in ("waypoints", "executed", "tokens")]
        for h, p in predictions.items()
    }
    return [
        {h: HorizonPrediction(*(field[i] for field in fields)) for h, fields in cut.items()}
        for i in range(parts)
    ]


def sensitivity_batch_size(
    predictor: Predictor, batch_size: int, history_length: int, has_camera: bool
) -> int:
    """Samples per batch of the pass: for a predictor `measure_sensitivity` stacks, so that a batch and its
    withheld copies fit in `batch_size` together; for any other, `batch_size` (one call per variant)."""
    if not predictor.batch_independent:
        return batch_size
    return max(1, batch_size // (1 + len(inputs_to_withhold(history_length, has_camera))))


def measure_sensitivity(
    predictor: Predictor,
    batches: Iterable[dict],
    horizons: list[int],
    history_length: int,
    cameras: list[str],
    neutral_goal: np.ndarray,
    inputs_of: Callable[[dict], tuple[np.ndarray, np.ndarray, dict]],
    seed: int = SENSITIVITY_SEED,
) -> dict[str, dict[str, Any]]:
    """Re-predict `batches` normally and with each input withheld; `inputs_of(batch)` gives (truth
    (B, T_max, 2), valid (B,), observation) as the evaluation hands them to the predictor. A
    batch-independent predictor gets a batch and its withheld copies in one call (one decoding loop
    instead of four: the longest answer sets a generation's steps), any other one call per variant."""
    accumulator = SensitivityAccumulator(horizons)
    for batch in batches:
        truth, valid, observation = inputs_of(batch)
        variants = {"normal": observation} | {
            part: withhold(observation, part, history_length, cameras, neutral_goal)
            for part in applicable_inputs(observation, history_length, cameras)
        }
        if predictor.batch_independent:
            stacked = _seeded_predict(predictor, concatenate_batches(list(variants.values())), horizons, seed)
            predictions = dict(zip(variants, split_predictions(stacked, len(variants)), strict=True))
        else:
            predictions = {
                name: _seeded_predict(predictor, variant, horizons, seed)
                for name, variant in variants.items()
            }
        normal = predictions.pop("normal")
        accumulator.add(normal, predictions, truth, valid)
    return accumulator.summary()
