"""autotraces-eval's statistics and refusals: cluster-bootstrap intervals, paired comparisons, the goal
among the targets, and inputs that are refused by name before anything is written."""

import json
import logging
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from conversion.convert import ConvertConfig, convert
from conversion.merge import EPISODE_SOURCES as CONVERTER_EPISODE_SOURCES
from lerobot_autotraces.dataset_contract import NAVIGATION_METADATA
from lerobot_autotraces.eval import evaluate as evaluate_module
from lerobot_autotraces.eval.configuration_eval import DatasetRef, EvalConfig, PolicyRef
from lerobot_autotraces.eval.dataset_checks import EPISODE_SOURCES
from lerobot_autotraces.eval.evaluate import evaluate, main
from lerobot_autotraces.eval.metrics import (
    INTERVAL_METRICS,
    Bootstrap,
    EvalError,
    HorizonAccumulator,
    cluster_bootstrap_ci,
    compare_predictions,
    goal_in_targets,
    paired_difference,
)
from lerobot_autotraces.world.configuration_world import SampleDataConfig
from lerobot_autotraces.world.raw_writers import write_gnm_folder
from lerobot_autotraces.world.sample_data import write_sample_dataset
from tests.fixtures import build, refusal

BIN = Path(sys.executable).parent


def _sample(root: Path, **overrides) -> str:
    fields = dict(output_dir=root, episodes=3, frames=24, use_videos=False)
    write_sample_dataset(SampleDataConfig(**{**fields, **overrides}))
    return str(root)


def _eval(root: str, out: Path, **overrides) -> dict:
    fields = dict(baseline="constant_velocity", dataset=DatasetRef(root=root), output_dir=str(out))
    return evaluate(EvalConfig(**{**fields, **overrides}))


def _set_value(root: str, key: str, row: int, value: float) -> None:
    """Overwrite one number of `key` at dataset row `row` in the dataset's parquet file."""
    parquet = next((Path(root) / "data").rglob("*.parquet"))
    table = pq.read_table(parquet)
    column = table.schema.get_field_index(key)
    values = np.stack(table.column(column).to_pylist()).astype(np.float32)
    values[row, 0] = value
    array = pa.array(list(values), type=table.schema.field(column).type)
    pq.write_table(table.set_column(column, table.schema.field(column), array), parquet)


# ---- intervals ----------------------------------------------------------------------------------------


def _correlated(clusters: int = 12, per_cluster: int = 40, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Values sharing a per-cluster offset (sd 1) plus small per-sample noise (sd 0.1)."""
    rng = np.random.default_rng(seed)
    ids = np.repeat(np.arange(clusters), per_cluster)
    return rng.normal(0.0, 1.0, clusters)[ids] + rng.normal(0.0, 0.1, ids.size), ids


def test_cluster_interval_brackets_the_mean_and_is_wider_than_a_per_sample_one_on_correlated_data():
    values, clusters = _correlated()
    by_cluster = cluster_bootstrap_ci(values, clusters)
    per_sample = cluster_bootstrap_ci(values, np.arange(values.size))
    assert by_cluster[0] < values.mean() < by_cluster[1]
    assert per_sample[0] < values.mean() < per_sample[1]
    # 12 independent units, not 480: the honest interval is several times wider.
    assert by_cluster[1] - by_cluster[0] > 4 * (per_sample[1] - per_sample[0])
    assert cluster_bootstrap_ci(values, clusters) == by_cluster  # seeded
    assert cluster_bootstrap_ci(values, np.zeros(values.size)) is None  # one recording: no spread known


@pytest.mark.slow
def test_evaluation_stores_intervals_and_per_sample_errors(sample_dataset_root, tmp_path):
    metrics = _eval(sample_dataset_root, tmp_path)
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    assert on_disk == json.loads(json.dumps(metrics))
    assert on_disk["n_recordings"] == 3  # the sample data's 3 episodes
    assert on_disk["bootstrap"]["cluster"] == "episode" and on_disk["bootstrap"]["resamples"] == 2000
    assert str(EPISODE_SOURCES) in on_disk["bootstrap"]["cluster_note"]
    arrays = np.load(tmp_path / "predictions.npz")
    for h, row in on_disk["horizons"].items():
        for metric in INTERVAL_METRICS:
            low, high = row[f"{metric}_ci"]
            assert low <= row[metric] <= high, (h, metric)
        assert row["L2_ci"][0] < row["L2_ci"][1] and row["n_recordings"] == 3
        per_sample = arrays[f"L2_{h}"]
        assert np.isfinite(per_sample).sum() == row["n"]
        assert np.nanmean(per_sample) == pytest.approx(row["L2"])
        assert row["L2_ci"] == cluster_bootstrap_ci(per_sample, arrays["cluster"], Bootstrap())
    assert set(arrays["cluster"]) == {"episode 0", "episode 1", "episode 2"}
    assert arrays["index"].tolist() == list(range(72)) and arrays["episode_index"].max() == 2
    table = (tmp_path / "metrics.md").read_text()
    low, high = on_disk["horizons"]["5"]["L2_ci"]
    assert f"{on_disk['horizons']['5']['L2']:.3f} ± {(high - low) / 2:.3f}" in table
    assert f"[{low:.3f}, {high:.3f}]" in table and "goal_in_targets" in table
    assert "L2_ci_low" in (tmp_path / "metrics.csv").read_text()


def _converted(tmp_path: Path) -> Path:
    """A GNM conversion of 3 recordings; one has an undecodable image, so it is cut into 2 episodes."""
    t = np.arange(0.0, 30.0, 0.25)  # 4 Hz, the default native rate of GNM folders
    raw = tmp_path / "raw"
    for i, (speed, turn) in enumerate([(1.0, 0.0), (0.8, 0.1), (1.2, -0.08)]):
        yaw = turn * t
        x = np.cumsum(speed * 0.25 * np.cos(yaw))
        y = np.cumsum(speed * 0.25 * np.sin(yaw))
        images = [np.full((48, 64, 3), 40 * i + k % 50, np.uint8) for k in range(t.size)]
        if i == 1:
            images[60] = b"\xff\xd8 not a jpeg"  # t = 15 s
        write_gnm_folder(raw / f"traj_{i}", np.stack([x, y], axis=1), yaw, images)
    # Everything in train (a val split, where the converter draws one, would take a recording away).
    splits = {"test_fraction": 0.0} | (
        {"val_fraction": 0.0} if hasattr(ConvertConfig, "val_fraction") else {}
    )
    cfg = ConvertConfig(source="gnm", raw_dir=raw, output_dir=tmp_path / "conv", use_videos=False, **splits)
    convert(cfg)
    return tmp_path / "conv" / "train"


@pytest.mark.slow
def test_recordings_named_by_the_converter_are_the_clusters(tmp_path):
    assert EPISODE_SOURCES == CONVERTER_EPISODE_SOURCES
    root = _converted(tmp_path)
    metrics = _eval(str(root), tmp_path / "eval")
    arrays = np.load(tmp_path / "eval" / "predictions.npz")
    assert metrics["bootstrap"]["cluster"] == "recording" and metrics["n_recordings"] == 3
    assert len(set(arrays["episode_index"].tolist())) == 4  # 4 episodes from 3 recordings
    assert set(arrays["cluster"]) == {"traj_0", "traj_1", "traj_2"}
    episodes_of: dict[str, set[int]] = {}
    for cluster, episode in zip(arrays["cluster"].tolist(), arrays["episode_index"].tolist(), strict=True):
        episodes_of.setdefault(cluster, set()).add(episode)
    assert len(episodes_of["traj_1"]) == 2  # both episodes of traj_1 are one cluster
    by_recording = metrics["horizons"]["5"]["L2_ci"]
    assert by_recording == cluster_bootstrap_ci(arrays["L2_5"], arrays["cluster"])
    assert by_recording != cluster_bootstrap_ci(arrays["L2_5"], arrays["episode_index"])
    assert by_recording != cluster_bootstrap_ci(arrays["L2_5"], np.arange(arrays["L2_5"].size))


# ---- paired comparisons -------------------------------------------------------------------------------


def test_paired_difference_says_beats_only_when_the_interval_excludes_zero():
    noise, clusters = _correlated()
    b = np.abs(noise) + 1.0
    better = paired_difference(b - 0.5 + 0.01 * noise, b, clusters)
    assert better.ci[1] < 0 and better.beats and not better.loses
    assert better.verdict("x", "y") == "x beats y" and better.mean == pytest.approx(-0.5, abs=0.05)
    assert paired_difference(b, b - 0.5, clusters).verdict("x", "y") == "y beats x"
    # A small shift under a large recording-level spread: per sample it looks decisive, per recording not.
    shifted = b + 0.1 + noise
    honest = paired_difference(shifted, b, clusters)
    naive = paired_difference(shifted, b, np.arange(b.size))
    assert honest.ci[0] < 0 < honest.ci[1] and not honest.beats and not honest.loses
    assert honest.verdict() == "no significant difference"
    assert naive.ci[0] > 0 and naive.loses
    # Higher is better (IEAcc): a executes where b does not.
    executed_a, executed_b = np.ones(b.size), (noise > 0.5).astype(float)
    assert paired_difference(executed_a, executed_b, clusters, lower_is_better=False).beats
    # NaN (no T real steps) is left out of both; one cluster gives no interval and never "beats".
    a = b - 1.0
    a[:5] = np.nan
    assert paired_difference(a, b, clusters).n == b.size - 5
    assert not paired_difference(a, b, np.zeros(b.size)).beats


@pytest.mark.slow
def test_compare_to_reports_paired_differences(sample_dataset_root, tmp_path):
    _eval(sample_dataset_root, tmp_path / "cv", max_samples=40)
    metrics = _eval(
        sample_dataset_root,
        tmp_path / "gl",
        baseline="goal_line",
        max_samples=40,
        compare_to=str(tmp_path / "cv"),
    )
    comparison = metrics["comparison"]
    assert comparison["against"] == "constant_velocity" and set(comparison["horizons"]) == {"5", "8", "10"}
    for row in comparison["horizons"].values():
        assert set(row) == {"L2", "L1", "FDE", "IEAcc"}
        for metric, d in row.items():
            low, high = d["difference_ci"]
            assert low <= d["difference"] <= high
            excludes = high < 0 if d["lower_is_better"] else low > 0
            assert d["beats"] == excludes, metric
            if d["beats"]:
                assert d["verdict"] == "goal_line beats constant_velocity"
            elif low <= 0 <= high:
                assert d["verdict"] == "no significant difference"
    assert comparison["horizons"]["10"]["IEAcc"]["verdict"] == "no significant difference"  # both 100 %
    assert json.loads((tmp_path / "gl" / "metrics.json").read_text())["comparison"] == comparison
    assert (
        "## Paired differences: goal_line against constant_velocity"
        in (tmp_path / "gl" / "metrics.md").read_text()
    )
    # The function the benchmark calls reads the same files; against itself every difference is zero.
    itself = compare_predictions(tmp_path / "cv", tmp_path / "cv")
    assert itself["5"]["L2"]["difference"] == 0.0 and not itself["5"]["L2"]["beats"]


@pytest.mark.slow
def test_compare_to_refuses_other_samples_or_an_unfinished_evaluation(sample_dataset_root, tmp_path):
    _eval(sample_dataset_root, tmp_path / "cv", max_samples=30)
    with pytest.raises(EvalError, match="same samples"):
        _eval(sample_dataset_root, tmp_path / "gl", baseline="goal_line", compare_to=str(tmp_path / "cv"))
    (tmp_path / "cv" / "metrics.json").unlink()
    with pytest.raises(EvalError, match="has no metrics.json"):
        _eval(sample_dataset_root, tmp_path / "gl", max_samples=30, compare_to=str(tmp_path / "cv"))


# ---- the goal among the targets -----------------------------------------------------------------------


def test_goal_in_targets_hand_case():
    truth = np.array([[[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]] * 2)
    goal = np.array([[2.0, 0.0005], [3.0, 0.002]])  # within 1 mm of target 2; 2 mm off target 3
    assert goal_in_targets(goal, truth, 3).tolist() == [True, False]
    assert goal_in_targets(goal, truth, 1).tolist() == [False, False]
    acc = HorizonAccumulator(3)
    acc.add(truth, truth, np.array([True, True]), np.zeros(2), goal=goal)
    assert acc.summary()["goal_in_targets"] == 0.5


@pytest.mark.slow
def test_goal_equal_to_the_eighth_target_is_counted_and_warned_about(tmp_path, caplog):
    root = _sample(tmp_path / "goal8", goal_horizon_s=8.0)  # the goal is the pose 8 steps ahead
    with caplog.at_level(logging.WARNING, logger="lerobot_autotraces.eval.evaluate"):
        metrics = _eval(root, tmp_path / "out")
    rows = metrics["horizons"]
    assert rows["8"]["goal_in_targets"] == 1.0 and rows["10"]["goal_in_targets"] == 1.0
    # T=5: 20 samples per episode have 5 real steps (frames 0-19 of 24); only frame 19's goal, clamped to
    # the episode's final pose 5 steps ahead, is among its 5 targets.
    assert rows["5"]["goal_in_targets"] == pytest.approx(1 / 20)
    warned = [r.getMessage() for r in caplog.records if "goal lies" in r.getMessage()]
    assert len(warned) == 1 and "8 steps" in warned[0] and "T=10" in warned[0]
    assert json.loads((tmp_path / "out" / "metrics.json").read_text())["goal_horizon_steps"] == 8
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="lerobot_autotraces.eval.evaluate"):
        _eval(root, tmp_path / "short", horizons=[5])
    assert not [r for r in caplog.records if "goal lies" in r.getMessage()]


# ---- refusals -----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("key", "row", "value"), [("observation.state", 30, float("nan")), ("action", 40, float("inf"))]
)
@pytest.mark.slow
def test_non_finite_inputs_are_refused_naming_frame_episode_and_key(
    sample_dataset_root, tmp_path, key, row, value
):
    root = tmp_path / "bad"
    shutil.copytree(sample_dataset_root, root)
    _set_value(str(root), key, row, value)
    out = tmp_path / "out"
    with pytest.raises(EvalError, match=rf"'{key}' of dataset frame {row} \(episode 1\)"):
        _eval(str(root), out)
    assert not (out / "metrics.json").exists()
    # A frame the chosen samples never read does not stop them: frame 40 is only in episode 1.
    ok = _eval(str(root), out, max_samples=2)  # frames 0 and 71
    assert ok["horizons"]["5"]["n"] >= 1


def test_main_exits_with_one_line_naming_the_frame(sample_dataset_root, tmp_path, monkeypatch, capsys):
    root = tmp_path / "bad"
    shutil.copytree(sample_dataset_root, root)
    _set_value(str(root), "observation.state", 30, float("nan"))
    args = [
        "autotraces-eval",
        "--baseline=constant_velocity",
        f"--dataset.root={root}",
        f"--output_dir={tmp_path}",
    ]
    monkeypatch.setattr(sys, "argv", args)
    message = refusal(capsys, main)
    assert message.startswith("autotraces-eval: 'observation.state' of dataset frame 30 (episode 1)")


@pytest.fixture(scope="module")
def l8_checkpoint(sample_dataset_root, tmp_path_factory) -> Path:
    """A real tiny AutoTraces checkpoint for L = 8 past waypoints, saved as lerobot-train saves it."""
    policy, pre, post, _ = build(sample_dataset_root)
    path = tmp_path_factory.mktemp("l8") / "pretrained_model"
    policy.save_pretrained(path)
    pre.save_pretrained(path)
    post.save_pretrained(path)
    return path


@pytest.mark.slow
def test_a_checkpoint_for_another_history_length_is_refused(l8_checkpoint, tmp_path):
    root = _sample(tmp_path / "l9", history_length=9)
    out = tmp_path / "out"
    with pytest.raises(EvalError) as refused:
        _eval(root, out, baseline=None, policy=PolicyRef(path=str(l8_checkpoint)))
    message = str(refused.value)
    assert "of 18 values (history_length=8)" in message and "of 20 values (history_length=9)" in message
    assert not out.exists()
    env = dict(os.environ, HF_HUB_OFFLINE="1")
    command = [str(BIN / "autotraces-eval"), f"--policy.path={l8_checkpoint}", f"--dataset.root={root}"]
    result = subprocess.run(
        [*command, f"--output_dir={out}"], capture_output=True, text=True, env=env, timeout=600
    )
    assert result.returncode == 2  # bad input
    assert result.stderr.strip().splitlines()[-1] == f"autotraces-eval: {message}"
    assert "evaluate.py" not in result.stderr and not out.exists()


def test_navigation_history_length_disagreeing_is_refused(sample_dataset_root, l8_checkpoint, tmp_path):
    root = tmp_path / "nav9"
    shutil.copytree(sample_dataset_root, root)
    navigation = json.loads((root / NAVIGATION_METADATA).read_text())
    (root / NAVIGATION_METADATA).write_text(json.dumps({**navigation, "history_length": 9}))
    for method in (dict(), dict(baseline=None, policy=PolicyRef(path=str(l8_checkpoint)))):
        with pytest.raises(
            EvalError, match=r"says history_length=9, but 'observation.state' holds 18 values"
        ):
            _eval(str(root), tmp_path / "out", **method)
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_metrics_json_is_written_last_and_a_killed_run_leaves_none(
    sample_dataset_root, tmp_path, monkeypatch
):
    _eval(sample_dataset_root, tmp_path, max_samples=8)
    done = tmp_path / "metrics.json"
    assert done.stat().st_mtime_ns >= (tmp_path / "predictions.npz").stat().st_mtime_ns
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []  # no partial file left

    def killed(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(evaluate_module, "plot_l2_against_horizon", killed)
    with pytest.raises(KeyboardInterrupt):
        _eval(sample_dataset_root, tmp_path, max_samples=8)
    assert not done.exists()  # the earlier run's metrics.json does not vouch for these outputs
