"""autotraces-eval's spread and input sensitivity: a method that writes one trajectory whatever it sees is
reported as such (spread 0, nothing moves), and a method that reads an input moves when it is withheld."""

import json

import numpy as np
import pytest
import torch

from lerobot_autotraces.dataset_contract import IMAGE_KEY, STATE_KEY
from lerobot_autotraces.eval.configuration_eval import DatasetRef, EvalConfig
from lerobot_autotraces.eval.evaluate import evaluate
from lerobot_autotraces.eval.metrics import EvalError, prediction_spread
from lerobot_autotraces.eval.predictors import HorizonPrediction, Predictor
from lerobot_autotraces.eval.sensitivity import measure_sensitivity, sensitivity_batch_size, withhold

INPUTS = ("camera", "history", "goal")


class ConstantPredictor(Predictor):
    """One trajectory for every input: what the trained policies were found to do."""

    name = "constant"

    def predict(self, batch: dict, horizons: list[int]) -> dict[int, HorizonPrediction]:
        size = batch[STATE_KEY].shape[0]
        line = np.stack([np.arange(1, max(horizons) + 1) * 0.9, np.full(max(horizons), 0.1)], axis=-1)
        waypoints = np.broadcast_to(line, (size, *line.shape)).copy()
        return {
            h: HorizonPrediction(waypoints[:, :h], np.ones(size, bool), np.zeros(size, int)) for h in horizons
        }


class NoisyConstantPredictor(ConstantPredictor):
    """Ignores its inputs but samples noise (as Diffusion does): only the torch seed decides its answer."""

    name = "noisy_constant"

    def predict(self, batch: dict, horizons: list[int]) -> dict[int, HorizonPrediction]:
        out = super().predict(batch, horizons)
        noise = torch.randn(batch[STATE_KEY].shape[0], max(horizons), 2).numpy()
        return {
            h: HorizonPrediction(p.waypoints + noise[:, :h], p.executed, p.tokens) for h, p in out.items()
        }


class TexturePredictor(ConstantPredictor):
    """Reads the camera only: steers by the image's contrast (its pixels' spread around their mean)."""

    name = "texture"

    def predict(self, batch: dict, horizons: list[int]) -> dict[int, HorizonPrediction]:
        out = super().predict(batch, horizons)
        contrast = batch[IMAGE_KEY].float().flatten(2).std(dim=-1).mean(dim=-1).numpy()  # (B,)
        return {
            h: HorizonPrediction(p.waypoints + contrast[:, None, None], p.executed, p.tokens)
            for h, p in out.items()
        }


def _eval(root: str, out, predictor: Predictor | None = None, **overrides) -> dict:
    fields = dict(dataset=DatasetRef(root=root), output_dir=str(out), bootstrap_resamples=0)
    if predictor is None:
        fields["baseline"] = "constant_velocity"
    return evaluate(EvalConfig(**{**fields, **overrides}), predictor=predictor)


def _moved(metrics: dict, part: str) -> list[float]:
    return [row[part]["displacement"] for row in metrics["sensitivity"]["horizons"].values()]


def test_spread_hand_case():
    predicted = np.array([[1.0, 0.0], [3.0, 0.0]])
    truth = np.array([[0.0, 0.0], [6.0, 8.0]])
    row = prediction_spread(predicted, truth)
    assert row["pred_std_x"] == 1.0 and row["pred_std_y"] == 0.0
    assert row["truth_std_x"] == 3.0 and row["truth_std_y"] == 4.0 and row["truth_std"] == 5.0
    assert row["ratio"] == pytest.approx(0.2) and row["n"] == 2
    assert prediction_spread(predicted, np.zeros((2, 2)))["ratio"] is None  # the truth does not spread
    assert prediction_spread(np.zeros((0, 2)), np.zeros((0, 2)))["pred_std"] is None


def test_withholding_replaces_one_input_by_its_neutral_value():
    images = torch.rand(2, 3, 3, 4, 5)  # (B, F, C, H, W)
    state = torch.arange(2 * 3 * 6, dtype=torch.float32).reshape(2, 3, 6)  # L = 2
    observation = {IMAGE_KEY: images, STATE_KEY: state, "task": ["a", "b"]}
    camera = withhold(observation, "camera", 2, [IMAGE_KEY], np.zeros(2))[IMAGE_KEY]
    assert camera.shape == images.shape
    assert torch.allclose(camera, images.mean(dim=(-2, -1), keepdim=True).expand_as(images))
    history = withhold(observation, "history", 2, [IMAGE_KEY], np.zeros(2))[STATE_KEY]
    assert (history[..., :4] == 0).all() and torch.equal(history[..., 4:], state[..., 4:])
    goal = withhold(observation, "goal", 2, [IMAGE_KEY], np.array([7.0, -1.0]))
    assert (goal[STATE_KEY][..., 4:] == torch.tensor([7.0, -1.0])).all()
    assert torch.equal(goal[STATE_KEY][..., :4], state[..., :4]) and goal[IMAGE_KEY] is images
    assert torch.equal(observation[STATE_KEY], torch.arange(36, dtype=torch.float32).reshape(2, 3, 6))


@pytest.mark.parametrize("predictor", [ConstantPredictor(), NoisyConstantPredictor()], ids=lambda p: p.name)
@pytest.mark.slow
def test_a_method_that_ignores_its_inputs_moves_nowhere_and_does_not_spread(
    predictor, sample_dataset_root, tmp_path
):
    metrics = _eval(sample_dataset_root, tmp_path, predictor, sensitivity_samples=10, batch_size=4)
    section = metrics["sensitivity"]
    assert section["samples"] == 10 and set(section["horizons"]) == {"5", "8", "10"}
    for part in INPUTS:
        assert _moved(metrics, part) == pytest.approx([0.0] * 3, abs=1e-9)
    for row in section["horizons"].values():  # its error does not change either
        assert all(row[part]["L2"] == pytest.approx(row["L2"]) for part in INPUTS)
    if predictor.name == "constant":
        for row in metrics["spread"].values():
            assert row["pred_std"] == pytest.approx(0.0, abs=1e-9)
            assert row["ratio"] == pytest.approx(0.0, abs=1e-9)
            assert row["truth_std"] > 0.1 and row["n"] > 0
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    assert on_disk["spread"] == metrics["spread"] and on_disk["sensitivity"] == section
    report = (tmp_path / "metrics.md").read_text()
    assert "## Prediction spread" in report and "## Input sensitivity" in report
    assert f"| {predictor.name} | 5 | 10 |" in report


@pytest.mark.slow
def test_constant_velocity_moves_when_the_history_is_withheld_and_not_for_the_camera_or_goal(
    sample_dataset_root, tmp_path
):
    metrics = _eval(sample_dataset_root, tmp_path)
    assert metrics["sensitivity"]["samples"] == 32  # the default, of the 72 evaluated samples
    assert all(moved > 0.5 for moved in _moved(metrics, "history"))  # standing still: it predicts no motion
    assert _moved(metrics, "camera") == [0.0] * 3 and _moved(metrics, "goal") == [0.0] * 3
    assert all(0.1 < row["ratio"] < 10 for row in metrics["spread"].values())
    csv = (tmp_path / "metrics.csv").read_text().splitlines()
    assert "spread_ratio" in csv[0] and "history_withheld_displacement" in csv[0] and len(csv) == 4


@pytest.mark.slow
def test_goal_line_moves_when_the_goal_is_withheld(sample_dataset_root, tmp_path):
    metrics = _eval(sample_dataset_root, tmp_path, baseline="goal_line", sensitivity_samples=8)
    assert all(moved > 0 for moved in _moved(metrics, "goal")) and _moved(metrics, "camera") == [0.0] * 3
    neutral = metrics["sensitivity"]["neutral"]["goal_value"]
    assert len(neutral) == 2 and np.isfinite(neutral).all()


@pytest.mark.slow
def test_a_method_that_reads_the_camera_moves_when_it_is_withheld(sample_dataset_root, tmp_path):
    metrics = _eval(sample_dataset_root, tmp_path, TexturePredictor(), sensitivity_samples=6)
    assert all(moved > 0 for moved in _moved(metrics, "camera"))
    assert _moved(metrics, "history") == [0.0] * 3 and _moved(metrics, "goal") == [0.0] * 3


@pytest.mark.slow
def test_sensitivity_samples_zero_disables_and_negative_is_refused(sample_dataset_root, tmp_path):
    metrics = _eval(sample_dataset_root, tmp_path, sensitivity_samples=0, horizons=[5])
    assert metrics["sensitivity"] is None and metrics["spread"]["5"]["n"] > 0
    assert "not measured (--sensitivity_samples=0)" in (tmp_path / "metrics.md").read_text()
    with pytest.raises(EvalError, match=r"--sensitivity_samples must be .* in \[0, 100000\], got -1\."):
        _eval(sample_dataset_root, tmp_path / "refused", sensitivity_samples=-1)
    assert not (tmp_path / "refused").exists()


class ReadsEverything(TexturePredictor):
    """Reads the camera, the history and the goal, one sample at a time; counts its calls."""

    name = "reads_everything"

    def __init__(self, batch_independent: bool):
        self.batch_independent = batch_independent
        self.calls: list[int] = []

    def predict(self, batch: dict, horizons: list[int]) -> dict[int, HorizonPrediction]:
        self.calls.append(len(batch["task"]))
        out = super().predict(batch, horizons)
        state = batch[STATE_KEY][:, -1].numpy()  # (B, 2L+2): L = 2 past waypoints, then the goal
        shift = (state[:, :4].sum(axis=1) * 0.1 + state[:, 4] * 0.01)[:, None, None]
        return {h: HorizonPrediction(p.waypoints + shift, p.executed, p.tokens) for h, p in out.items()}


def test_a_batch_independent_method_is_measured_in_one_call_per_batch_with_the_same_result():
    generator = torch.Generator().manual_seed(0)
    batches = [
        {
            IMAGE_KEY: torch.rand(size, 2, 3, 4, 5, generator=generator),
            STATE_KEY: torch.randn(size, 2, 6, generator=generator),
            "task": [f"go {i}" for i in range(size)],
            "truth": torch.randn(size, 10, 2, generator=generator).numpy(),
        }
        for size in (3, 2)
    ]

    def inputs_of(batch):
        observation = {k: v for k, v in batch.items() if k != "truth"}
        return batch["truth"], np.full(len(batch["task"]), 10), observation

    results = {}
    for independent in (False, True):
        predictor = ReadsEverything(independent)
        results[independent] = measure_sensitivity(
            predictor, batches, [5, 10], 2, [IMAGE_KEY], np.array([3.0, 1.0]), inputs_of
        )
        assert predictor.calls == ([12, 8] if independent else [3, 3, 3, 3, 2, 2, 2, 2])
    for h in ("5", "10"):
        stacked, separate = results[True][h], results[False][h]
        assert stacked["L2"] == pytest.approx(separate["L2"])
        for part in INPUTS:
            assert stacked[part] == pytest.approx(separate[part])
    for part in INPUTS:  # it reads every input, so every input moves it
        assert results[True]["10"][part]["displacement"] > 0.001
    stacks, calls_each = ReadsEverything(True), ReadsEverything(False)
    assert sensitivity_batch_size(stacks, 24, 2, True) == 6  # 6 + 3 withheld copies of 6 = 24
    assert sensitivity_batch_size(stacks, 24, 0, False) == 12
    assert sensitivity_batch_size(stacks, 3, 2, True) == 1
    assert sensitivity_batch_size(calls_each, 24, 2, True) == 24  # one call per variant: the batch as asked
