"""autotraces-combine: converted datasets merged into one, with their meaning, provenance and robots kept;
contradicting or overlapping inputs refused with nothing written."""

import json
import shutil

import numpy as np
import pytest
from lerobot.datasets import LeRobotDataset

from conversion.combine import CombineConfig, combine, main
from conversion.convert import convert
from conversion.errors import ConversionError
from lerobot_autotraces.cot.writer import write_rationales
from lerobot_autotraces.dataset_contract import read_navigation_metadata
from tests.conversion.test_conversion import Synthetic, columns, config
from tests.fixtures import episode_sources, refusal, run_cli


@pytest.fixture(scope="module")
def converted(tmp_path_factory):
    """Two train splits of different robots (one recording each with two paths), and one of another L."""
    tmp = tmp_path_factory.mktemp("combine")
    roots = {}
    for name, robot, paths, history in [
        ("a", "jackal", ("circle",), 8),
        ("b", "spot", ("line", "circle"), 8),
    ]:
        recordings = [
            Synthetic(f"{name}{i}", path, duration_s=12.0, robot=robot) for i, path in enumerate(paths)
        ]
        convert(
            config(tmp, output_dir=tmp / name, history=history, val_fraction=0.0, test_fraction=0.0),
            recordings,
        )
        roots[name] = tmp / name / "train"
    recordings = [Synthetic("c0", duration_s=12.0)]
    convert(config(tmp, output_dir=tmp / "c", history=4, val_fraction=0.0, test_fraction=0.0), recordings)
    roots["short_history"] = tmp / "c" / "train"
    return tmp, roots


def test_combined_dataset_keeps_every_frame_its_provenance_and_meaning(converted):
    tmp, roots = converted
    out = tmp / "combined"
    result = combine(CombineConfig(datasets=f"{roots['a']},{roots['b']}", output_dir=out))
    assert (result["episodes"], result["frames"]) == (3, 33)
    dataset = LeRobotDataset("x", root=out)
    assert (dataset.num_episodes, dataset.num_frames, dataset.meta.robot_type) == (3, 33, "jackal,spot")
    combined, first, second = columns(out), columns(roots["a"]), columns(roots["b"])
    for key in ("observation.state", "action", "pose"):
        np.testing.assert_array_equal(combined[key], np.concatenate([first[key], second[key]]))
    np.testing.assert_array_equal(combined["episode_index"], np.repeat([0, 1, 2], 11))
    sources = episode_sources(out)
    assert [s["recording"] for s in sources] == ["a0", "b0", "b1"]
    assert [s["episode_index"] for s in sources] == [0, 1, 2]
    assert sources[1:] == [
        {**s, "episode_index": s["episode_index"] + 1} for s in episode_sources(roots["b"])
    ]
    navigation = read_navigation_metadata(out)
    assert navigation["history_length"] == 8 and navigation["robot"] == "jackal,spot"
    assert navigation["conversion"] == {"combined_from": f"{roots['a']}, {roots['b']}"}
    assert [c["dataset"] for c in navigation["combined_conversions"]] == [str(roots["a"]), str(roots["b"])]
    assert sorted(p.name for p in tmp.iterdir() if p.name.startswith("combined")) == ["combined"]
    card = (out / "README.md").read_text()
    assert "jackal,spot" in card and "3 source recordings, 3 episodes" in card


def test_the_command_exits_0_and_prints_its_counts(converted):
    tmp, roots = converted
    result = run_cli(
        "autotraces-combine", f"--datasets={roots['a']},{roots['b']}", f"--output_dir={tmp / 'cli'}"
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert json.loads(result.stdout.strip().splitlines()[-1])["episodes"] == 3


def test_an_annotated_dataset_combines_with_a_plain_one_without_its_rationales(converted):
    tmp, roots = converted
    annotated = shutil.copytree(roots["b"], tmp / "annotated_b")  # e.g. a suite's train split, annotated
    write_rationales(annotated, {0: "Go straight: the corridor is clear."}, [0], "cot")
    assert LeRobotDataset("x", root=annotated).meta.has_language_columns
    out = tmp / "combined_annotated"
    result = combine(CombineConfig(datasets=f"{roots['a']},{annotated}", output_dir=out))
    dataset = LeRobotDataset("x", root=out)
    assert (result["frames"], dataset.num_frames) == (33, 33) and not dataset.meta.has_language_columns
    combined, plain = columns(out), columns(roots["b"])
    np.testing.assert_array_equal(combined["action"][11:], plain["action"])
    assert LeRobotDataset("x", root=annotated).meta.has_language_columns  # the source keeps its rationales


def test_contradicting_overlapping_or_repeated_datasets_are_refused_with_nothing_written(converted, capsys):
    tmp, roots = converted
    out = tmp / "refused"
    message = refusal(
        capsys, main, [f"--datasets={roots['a']},{roots['short_history']}", f"--output_dir={out}"]
    )
    assert "history_length=4 (not 8)" in message and "nothing is written" in message
    with pytest.raises(ConversionError, match="more than once"):
        combine(CombineConfig(datasets=f"{roots['a']},{roots['b']},{roots['a']}", output_dir=out))
    copy = shutil.copytree(roots["a"], tmp / "copy_of_a")  # the same recordings under another root
    with pytest.raises(ConversionError, match="recording a0 is in both"):
        combine(CombineConfig(datasets=f"{roots['a']},{copy}", output_dir=out))
    with pytest.raises(ConversionError, match="overlaps"):
        combine(CombineConfig(datasets=f"{roots['a']},{roots['b']}", output_dir=roots["a"] / "inner"))
    assert "at least two" in refusal(capsys, main, [f"--datasets={roots['a']}", f"--output_dir={out}"])
    assert not any(p.name.startswith("refused") for p in tmp.iterdir())
    (tmp / "no_sources").mkdir()
    with pytest.raises(ConversionError, match="no meta/info.json"):
        combine(CombineConfig(datasets=f"{roots['a']},{tmp / 'no_sources'}", output_dir=out))


def test_an_existing_output_is_replaced_only_when_asked_and_only_if_combine_wrote_it(converted):
    tmp, roots = converted
    out = tmp / "existing"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    cfg = CombineConfig(datasets=f"{roots['a']},{roots['b']}", output_dir=out)
    with pytest.raises(ConversionError, match="exists; pass --overwrite=true"):
        combine(cfg)
    cfg.overwrite = True
    with pytest.raises(ConversionError, match="no dataset autotraces-combine wrote; it is not replaced"):
        combine(cfg)
    with pytest.raises(ConversionError, match="not replaced"):  # nor a converted dataset
        combine(
            CombineConfig(
                datasets=f"{roots['a']},{roots['b']}", output_dir=roots["short_history"], overwrite=True
            )
        )
    assert (out / "keep.txt").read_text() == "mine" and (roots["short_history"] / "meta").is_dir()
    shutil.rmtree(out)
    assert combine(cfg)["episodes"] == 3
    cfg.datasets = f"{roots['b']},{roots['a']}"
    assert combine(cfg)["episodes"] == 3  # its own output is replaced
    assert episode_sources(out)[0]["recording"] == "b0"
    assert json.loads((out / "meta" / "info.json").read_text())["total_frames"] == 33
    assert sorted(p.name for p in tmp.iterdir() if p.name.startswith("existing")) == ["existing"]


def test_a_failed_merge_leaves_neither_output_nor_partial_and_the_sources_intact(converted, monkeypatch):
    tmp, roots = converted
    before = columns(roots["b"])

    def crash(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr("conversion.combine.aggregate_and_remove", crash)
    with pytest.raises(OSError, match="disk full"):
        combine(CombineConfig(datasets=f"{roots['a']},{roots['b']}", output_dir=tmp / "crashed"))
    assert not any(p.name.startswith("crashed") for p in tmp.iterdir())
    np.testing.assert_array_equal(columns(roots["b"])["observation.state"], before["observation.state"])
