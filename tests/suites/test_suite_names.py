"""A suite's names become folder names and a rerun removes folders: no name, link or claim may turn that
against anything outside the suite's output_dir, and each bad input is refused before anything runs."""

import os
from pathlib import Path

import pytest
import yaml

from lerobot_autotraces.suites.benchmark import main
from lerobot_autotraces.suites.owned_paths import UnsafeRemoval, check_name, remove_owned
from lerobot_autotraces.suites.training_runs import train_method
from tests.fixtures import refusal


@pytest.fixture
def victim(tmp_path) -> Path:
    """A folder with a file in it, outside every output_dir of these tests."""
    folder = tmp_path / "victim"
    (folder / "data").mkdir(parents=True)
    (folder / "data" / "keep.txt").write_text("precious")
    (folder / "keep.txt").write_text("precious")
    return folder


def _intact(victim: Path) -> bool:
    return (victim / "keep.txt").read_text() == "precious" and (
        victim / "data" / "keep.txt"
    ).read_text() == "precious"


def _suite(tmp_path: Path, **changes) -> dict:
    """A suite that would train one method and evaluate it and a baseline (on data that is not there:
    every case here must be refused before anything reads it)."""
    nowhere = str(tmp_path / "no_data")
    suite = {
        "name": "names",
        "output_dir": str(tmp_path / "out"),
        "train_dataset": {"name": "train", "root": nowhere, "repo_id": "local/none"},
        "test_datasets": [{"name": "test", "root": nowhere, "repo_id": "local/none"}],
        "methods": [
            {"name": "trained", "train_args": ["--policy.type=act", "--steps=2"]},
            {"name": "constant_velocity", "baseline": "constant_velocity"},
        ],
    }
    return suite | changes


def _refuse(capsys, tmp_path: Path, suite: dict) -> str:
    path = tmp_path / "suite.yaml"
    path.write_text(yaml.safe_dump(suite))
    line = refusal(capsys, main, [f"--config_path={path}"])
    assert line.startswith("autotraces-benchmark: "), line
    return line


def _method(name: str) -> dict:
    return {"name": name, "train_args": ["--policy.type=act", "--steps=2"]}


def _test_set(tmp_path: Path, name: str) -> dict:
    return {"name": name, "root": str(tmp_path / "no_data"), "repo_id": "local/none"}


def _bad_names(tmp_path: Path, victim: Path) -> dict[str, tuple[dict, str]]:
    """Case -> (suite changes, what the refusal must name)."""
    up = os.path.relpath(victim, tmp_path / "out" / "runs")  # ../../victim: runs/<name> is the victim
    up_from_eval = os.path.relpath(victim, tmp_path / "out" / "eval")
    return {
        "method-absolute": ({"methods": [_method(str(victim))]}, repr(str(victim))),
        "method-dotdot": ({"methods": [_method(up)]}, repr(up)),
        "method-dot": ({"methods": [_method("..")]}, "'..'"),
        "method-hidden": ({"methods": [_method(".cache")]}, "'.cache'"),
        "method-newline": ({"methods": [_method("a\nb")]}, repr("a\nb")),
        "method-duplicate": ({"methods": [_method("act"), _method("act")]}, "['act']"),
        "test-absolute": ({"test_datasets": [_test_set(tmp_path, str(victim))]}, repr(str(victim))),
        "test-dotdot": ({"test_datasets": [_test_set(tmp_path, up_from_eval)]}, repr(up_from_eval)),
        "test-duplicate": (
            {"test_datasets": [_test_set(tmp_path, "sample"), _test_set(tmp_path, "sample")]},
            "['sample']",
        ),
        "test-taken": ({"test_datasets": [_test_set(tmp_path, "runs")]}, "'runs'"),
        "suite-dotdot": ({"name": "../names"}, "'../names'"),
    }


CASES = [
    "method-absolute",
    "method-dotdot",
    "method-dot",
    "method-hidden",
    "method-newline",
    "method-duplicate",
    "test-absolute",
    "test-dotdot",
    "test-duplicate",
    "test-taken",
    "suite-dotdot",
]


@pytest.mark.parametrize("case", CASES)
def test_a_name_that_is_no_name_is_refused_before_anything_runs(case, capsys, tmp_path, victim):
    changes, named = _bad_names(tmp_path, victim)[case]
    line = _refuse(capsys, tmp_path, _suite(tmp_path, **changes))
    assert named in line, line
    assert _intact(victim)
    assert not (tmp_path / "out").exists()  # nothing built, trained or evaluated


def test_names_are_refused_before_the_synthetic_data_is_built(capsys, tmp_path, victim):
    suite = _suite(tmp_path, methods=[_method(str(victim))], synthetic={"episodes": 2})
    del suite["train_dataset"], suite["test_datasets"]
    assert repr(str(victim)) in _refuse(capsys, tmp_path, suite)
    assert _intact(victim) and not (tmp_path / "out").exists()


def test_a_run_or_evaluation_folder_that_is_a_link_is_refused_before_anything_runs(capsys, tmp_path, victim):
    # A method whose run folder is a link to the victim: a run without a checkpoint would be removed.
    (tmp_path / "out" / "runs").mkdir(parents=True)
    (tmp_path / "out" / "runs" / "linked_run").symlink_to(victim, target_is_directory=True)
    line = _refuse(capsys, tmp_path, _suite(tmp_path, methods=[_method("linked_run")]))
    assert "runs/linked_run" in line and "symbolic link" in line, line
    assert _intact(victim)
    assert sorted(p.name for p in (tmp_path / "out" / "runs").iterdir()) == ["linked_run"]  # none written

    # A test set whose eval folder is a link to the victim: an incomplete evaluation would be removed.
    (tmp_path / "out" / "eval").mkdir()
    (tmp_path / "out" / "eval" / "linked_eval").symlink_to(victim, target_is_directory=True)
    (victim / "constant_velocity").mkdir()
    (victim / "constant_velocity" / "keep.txt").write_text("precious")
    suite = _suite(
        tmp_path,
        test_datasets=[_test_set(tmp_path, "linked_eval")],
        methods=[{"name": "constant_velocity", "baseline": "constant_velocity"}],
    )
    line = _refuse(capsys, tmp_path, suite)
    assert "eval/linked_eval/constant_velocity" in line and "not inside" in line, line
    assert _intact(victim) and (victim / "constant_velocity" / "keep.txt").read_text() == "precious"


def test_train_method_itself_never_removes_a_linked_run_folder(tmp_path, victim):
    runs = tmp_path / "out" / "runs"
    runs.mkdir(parents=True)
    (runs / "link").symlink_to(victim, target_is_directory=True)
    with pytest.raises(UnsafeRemoval, match="symbolic link"):
        train_method("link", ["--steps=2"], "local/none", str(tmp_path), runs / "link", runs_root=runs)
    with pytest.raises(UnsafeRemoval, match="not inside"):
        train_method("x", ["--steps=2"], "local/none", str(tmp_path), runs / ".." / ".." / "victim", runs)
    assert _intact(victim) and not (victim.parent / "victim.args.json").exists()


def test_a_run_that_saved_no_checkpoint_is_removed_but_not_what_it_links_to(tmp_path, victim, monkeypatch):
    from lerobot_autotraces.suites import training_runs

    runs = tmp_path / "out" / "runs"
    (runs / "point" / "checkpoints").mkdir(parents=True)  # killed before its first checkpoint
    (runs / "point" / "checkpoints" / "elsewhere").symlink_to(victim, target_is_directory=True)
    (runs / "point.log").write_text("an earlier attempt")
    started = []

    def fake_train(name, args, log, steps, start=0):
        started.append((runs / "point").exists() or log.exists())
        raise RuntimeError("stopped here")

    monkeypatch.setattr(training_runs, "_run_lerobot_train", fake_train)
    with pytest.raises(RuntimeError, match="stopped here"):
        train_method("point", ["--steps=2"], "local/none", str(tmp_path), runs / "point", runs_root=runs)
    assert started == [False] and _intact(victim)


def test_a_run_with_a_saved_model_but_no_training_state_is_never_removed(tmp_path):
    runs = tmp_path / "out" / "runs"
    model = runs / "point" / "checkpoints" / "000100" / "pretrained_model" / "model.safetensors"
    model.parent.mkdir(parents=True)  # e.g. training_state/ pruned to save disk, or a copied-in run
    model.write_bytes(b"weights")
    with pytest.raises(UnsafeRemoval, match="holds a saved model"):
        train_method("point", ["--steps=2"], "local/none", str(tmp_path), runs / "point", runs_root=runs)
    assert model.read_bytes() == b"weights"


def test_remove_owned_removes_only_what_lies_strictly_inside_its_root(tmp_path, victim):
    root = tmp_path / "out" / "runs"
    (root / "run" / "checkpoints").mkdir(parents=True)
    (root / "run.log").write_text("log")
    # A link inside root pointing outside: refused, and its target stays.
    (root / "link").symlink_to(victim, target_is_directory=True)
    with pytest.raises(UnsafeRemoval, match="symbolic link"):
        remove_owned(root / "link", root)
    assert (root / "link").is_symlink() and _intact(victim)
    # Through a linked folder: resolves outside root, refused.
    with pytest.raises(UnsafeRemoval, match="not inside"):
        remove_owned(root / "link" / "data", root)
    # `..`, an absolute path and root itself: refused.
    for outside in (root / ".." / ".." / "victim", victim, root, root / "."):
        with pytest.raises(UnsafeRemoval, match="not inside"):
            remove_owned(outside, root)
    assert _intact(victim) and (root / "run" / "checkpoints").is_dir()
    # A folder holding a link out of root: removed, the link as a link, its target kept.
    (root / "run" / "checkpoints" / "out").symlink_to(victim, target_is_directory=True)
    assert remove_owned(root / "run", root) and not (root / "run").exists()
    assert remove_owned(root / "run.log", root) and not (root / "run.log").exists()
    assert not remove_owned(root / "never-written", root)
    assert _intact(victim)


@pytest.mark.parametrize(
    "name", ["act", "autotraces-point", "point-metres-boost-lr3e-4", "held_out_scene", "v1.2", "_x"]
)
def test_names_of_the_shipped_suites_are_names(name):
    assert check_name("method", name) == name


@pytest.mark.parametrize(
    ("claim", "named"),
    [
        # Metric names are case-sensitive: `l2` is refused, naming the valid ones.
        ({"better": "trained", "worse": "constant_velocity", "metric": "l2"}, "'l2' is not one of ['L2'"),
        ({"better": "trained", "worse": "ghost"}, "['ghost'] not among the suite's evaluated methods"),
        ({"better": "stage", "worse": "constant_velocity"}, "['stage'] not among"),
    ],
    ids=["lower-case-metric", "missing-method", "method-not-evaluated"],
)
def test_a_claim_is_checked_before_any_training(claim, named, capsys, tmp_path):
    methods = [
        {"name": "stage", "evaluate": False, "train_args": ["--policy.type=act", "--steps=2"]},
        *_suite(tmp_path)["methods"],
    ]
    line = _refuse(capsys, tmp_path, _suite(tmp_path, methods=methods, claims=[claim]))
    assert named in line, line
    if claim.get("metric") == "l2":
        assert "['L2', 'L1', 'FDE', 'IEAcc']" in line
    assert not (tmp_path / "out" / "runs").exists()


@pytest.mark.parametrize(
    ("changes", "named"),
    [
        ({"batch_size": 0}, "batch_size must be a whole number in [1, 4096], got 0"),
        ({"max_samples": -3}, "max_samples must be a whole number in [1, "),
        ({"closed_loop": {"tasks": ["office"], "episode_time_s": 1e9}}, "closed_loop.episode_time_s must be"),
        ({"closed_loop": {"tasks": ["office"], "seed": -1}}, "closed_loop.seed must be a whole number in"),
    ],
    ids=["batch-size-0", "negative-samples", "endless-episodes", "negative-seed"],
)
def test_sizes_out_of_range_are_refused_before_any_training(changes, named, capsys, tmp_path):
    line = _refuse(capsys, tmp_path, _suite(tmp_path, **changes))
    assert named in line, line
    assert not (tmp_path / "out" / "runs").exists()


def test_an_output_dir_that_is_a_file_is_refused(capsys, tmp_path):
    (tmp_path / "file").write_text("not a folder")
    line = _refuse(capsys, tmp_path, _suite(tmp_path, output_dir=str(tmp_path / "file")))
    assert "is a file, not a folder" in line


@pytest.mark.parametrize(
    "method",
    [
        {"name": "cv", "baseline": "constant_velocity", "world_pretrained_backbone": True},
        {"name": "point", "train_args": ["--policy.type=autotraces"], "world_pretrained_backbone": True},
    ],
    ids=["baseline", "no-resnet"],
)
def test_world_pretrained_perception_only_for_a_trained_act_or_diffusion(method, capsys, tmp_path):
    line = _refuse(capsys, tmp_path, _suite(tmp_path, methods=[method]))
    assert "world_pretrained_backbone" in line and "--policy.type=act" in line, line
    assert not (tmp_path / "out" / "runs").exists()
