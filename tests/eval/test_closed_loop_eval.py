"""`autotraces-eval --closed_loop.*`: seeded episodes, metrics with intervals, resumable, paired."""

import json
import logging
import shutil
from dataclasses import fields

import pytest

from lerobot_autotraces.eval.closed_loop import EPISODES_FILE, HIGHER_IS_BETTER, evaluate_closed_loop
from lerobot_autotraces.eval.configuration_eval import ClosedLoopConfig, EvalConfig
from lerobot_autotraces.eval.evaluate import main
from lerobot_autotraces.eval.metrics import EvalError
from lerobot_autotraces.suites.closed_loop_suite import ClosedLoopSpec, check_closed_loop_spec
from tests.fixtures import refusal

CLOSED_LOOP_FIELDS = {f.name for f in fields(ClosedLoopConfig)}


def _cfg(tmp_path, name: str, baseline: str, **overrides) -> EvalConfig:
    """A closed-loop run; overrides of ClosedLoopConfig's fields go into `closed_loop`, the rest beside it."""
    loop = dict(task="office", episodes=3, batch_size=2, episode_time_s=6)
    loop.update({k: v for k, v in overrides.items() if k in CLOSED_LOOP_FIELDS})
    rest = {k: v for k, v in overrides.items() if k not in CLOSED_LOOP_FIELDS}
    settings = dict(baseline=baseline, output_dir=str(tmp_path / name), bootstrap_resamples=200)
    return EvalConfig(closed_loop=ClosedLoopConfig(**loop), **{**settings, **rest})


@pytest.mark.slow
def test_metrics_with_intervals_over_seeded_episodes(tmp_path):
    result = evaluate_closed_loop(_cfg(tmp_path, "straight", "straight_to_goal"))
    assert result["seeds"] == [1000, 1001, 1002]
    assert set(result["metrics"]) == set(HIGHER_IS_BETTER)
    for name in ("success", "collision", "timeout", "path_length_ratio", "personal_space_share"):
        row = result["metrics"][name]
        assert row["n"] == 3 and row["ci"][0] <= row["mean"] <= row["ci"][1], name
    rows = [json.loads(line) for line in (tmp_path / "straight" / EPISODES_FILE).read_text().splitlines()]
    # Every episode ended one way: success, a collision or the time limit.
    for row in rows:
        m = row["metrics"]
        assert int(m["success"]) + int(m["collision"]) + int(m["timeout"]) == 1
    on_disk = json.loads((tmp_path / "straight" / "metrics.json").read_text())
    assert on_disk["metrics"] == result["metrics"]
    assert (tmp_path / "straight" / "rollouts.png").stat().st_size > 0
    assert "| success |" in (tmp_path / "straight" / "metrics.md").read_text()


@pytest.mark.slow
def test_the_same_seeds_give_the_same_episodes_and_a_rerun_resumes(tmp_path):
    first = evaluate_closed_loop(_cfg(tmp_path, "a", "constant_velocity", episodes=2))
    again = evaluate_closed_loop(_cfg(tmp_path, "b", "constant_velocity", episodes=2))
    assert first["metrics"] == again["metrics"]
    resumed = evaluate_closed_loop(_cfg(tmp_path, "a", "constant_velocity", episodes=3))
    lines = (tmp_path / "a" / EPISODES_FILE).read_text().splitlines()
    assert len(lines) == 3 and resumed["episodes"] == 3
    with pytest.raises(EvalError, match="other settings"):
        evaluate_closed_loop(_cfg(tmp_path, "a", "constant_velocity", episodes=3, episode_time_s=7))


@pytest.mark.slow
def test_paired_comparison_on_the_same_seeds(tmp_path):
    evaluate_closed_loop(_cfg(tmp_path, "still", "constant_velocity"))
    result = evaluate_closed_loop(
        _cfg(tmp_path, "straight", "straight_to_goal", compare_to=str(tmp_path / "still"))
    )
    paired = result["comparison"]["metrics"]
    # From rest, constant velocity never moves: it cannot collide, so driving at the goal collides no less.
    assert paired["collision"]["difference"] >= 0
    assert paired["collision"]["n"] == 3
    assert (
        "constant_velocity" in paired["collision"]["verdict"]
        or "no significant" in paired["collision"]["verdict"]
    )


@pytest.mark.slow
def test_the_expert_reaches_the_goal():
    from lerobot_autotraces.envs import SocialNavEnv

    env = SocialNavEnv(family="corridor")
    env.reset(seed=1000)
    for _ in range(120):
        _, _, terminated, truncated, info = env.step(env.expert_action())
        if terminated or truncated:
            break
    assert info["is_success"] and not info["social_metrics"]["collision"]


def test_unknown_reference_is_named(tmp_path):
    with pytest.raises(EvalError, match="goal_line"):
        evaluate_closed_loop(_cfg(tmp_path, "x", "goal_line"))


def test_a_reference_asked_to_steer_towards_a_later_waypoint_is_refused_before_it_drives(tmp_path):
    with pytest.raises(EvalError, match="steer_waypoint=2: --baseline=expert predicts no waypoints"):
        evaluate_closed_loop(_cfg(tmp_path, "x", "expert", steer_waypoint=2))
    assert not (tmp_path / "x" / "episodes.jsonl").exists()


def test_a_resumed_run_draws_the_first_episodes_again(tmp_path, monkeypatch):
    from lerobot_autotraces.eval import closed_loop

    drawn = []
    monkeypatch.setattr(closed_loop, "plot_rollouts", lambda pictures, path: drawn.append(pictures))
    evaluate_closed_loop(_cfg(tmp_path, "a", "straight_to_goal", episodes=2, max_plots=2))
    evaluate_closed_loop(_cfg(tmp_path, "a", "straight_to_goal", episodes=3, max_plots=2))
    first, resumed = drawn
    # The resumed run ran seed 1002 alone, yet draws seeds 1000 and 1001 as the first run did.
    assert [p.title for p in resumed] == [p.title for p in first]
    assert all("seed 100" + str(k) in p.title for k, p in enumerate(resumed))
    assert all(p.robot.shape == q.robot.shape and (abs(p.robot - q.robot) < 1e-4).all()
               for p, q in zip(first, resumed, strict=True))  # fmt: skip
    assert sorted(f.name for f in (tmp_path / "a" / "rollouts").iterdir()) == [
        "seed_1000.npz", "seed_1001.npz", "seed_1002.npz"
    ]  # fmt: skip


# Resuming from episodes.jsonl trusts none of it: every row is checked before anything runs.


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished 2-episode constant-velocity run (seeds 1000, 1001), copied by each test that edits it."""
    root = tmp_path_factory.mktemp("closed_loop")
    evaluate_closed_loop(_cfg(root, "run", "constant_velocity", episodes=2))
    return root / "run"


def _edited(finished, tmp_path, edit) -> tuple[str, list[str]]:
    """A copy of the finished run whose episodes.jsonl is `edit(lines)`; its folder and original lines."""
    out = tmp_path / "run"
    shutil.copytree(finished, out)
    lines = (out / EPISODES_FILE).read_text().splitlines(keepends=True)
    (out / EPISODES_FILE).write_text("".join(edit(lines)))
    return str(out), lines


def _cli(out: str, *extra: str) -> list[str]:
    """autotraces-eval arguments of the `finished` run."""
    settings = [
        "--closed_loop.task=office",
        "--closed_loop.episodes=2",
        "--closed_loop.batch_size=2",
        "--closed_loop.episode_time_s=6",
    ]
    return ["--baseline=constant_velocity", *settings, f"--output_dir={out}", *extra]


@pytest.mark.parametrize("tear", ["mid-json", "no-newline"])
@pytest.mark.slow
def test_a_torn_last_episode_is_dropped_with_a_warning_and_redone(finished, tmp_path, caplog, tear):
    cut = (lambda line: line[:40]) if tear == "mid-json" else (lambda line: line.rstrip("\n"))
    out, lines = _edited(finished, tmp_path, lambda lines: [lines[0], cut(lines[1])])
    with caplog.at_level(logging.WARNING):
        result = evaluate_closed_loop(_cfg(tmp_path, "run", "constant_velocity", episodes=2))
    assert "episodes.jsonl: line 2 is cut short" in caplog.text and "will be redone" in caplog.text
    assert result["episodes"] == 2 and result["seeds"] == [1000, 1001]
    text = (tmp_path / "run" / EPISODES_FILE).read_text()
    rows = [json.loads(line) for line in text.splitlines()]
    assert text.endswith("\n") and [row["seed"] for row in rows] == [1000, 1001]  # appended on a clean line
    redone = json.dumps(rows[1]["metrics"])
    assert redone == json.dumps(json.loads(lines[1])["metrics"])  # the same seed, the same episode


def test_a_broken_line_before_the_last_is_refused_naming_the_file_and_line(finished, tmp_path):
    out, _ = _edited(finished, tmp_path, lambda lines: [lines[0][:40] + "\n", lines[1]])
    before = (tmp_path / "run" / EPISODES_FILE).read_text()
    with pytest.raises(EvalError, match=r"run/episodes.jsonl line 1 is not valid JSON"):
        evaluate_closed_loop(_cfg(tmp_path, "run", "constant_velocity", episodes=2))
    assert (tmp_path / "run" / EPISODES_FILE).read_text() == before  # refused as found, not repaired
    assert (tmp_path / "run" / "metrics.json").is_file()  # nothing ran, nothing was removed
    out, _ = _edited(finished, tmp_path / "b", lambda lines: [lines[0], '{"seed": 1001}\n', lines[1]])
    with pytest.raises(EvalError, match=r"line 2 is no episode record: it has no 'metrics'"):
        evaluate_closed_loop(_cfg(tmp_path / "b", "run", "constant_velocity", episodes=2))


def test_an_episodes_file_that_is_a_link_is_refused_before_any_episode(tmp_path):
    elsewhere = tmp_path / "elsewhere.jsonl"
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / EPISODES_FILE).symlink_to(elsewhere)
    with pytest.raises(EvalError, match="episodes.jsonl is a symbolic link"):
        evaluate_closed_loop(_cfg(tmp_path, "run", "constant_velocity", episodes=1))
    assert not elsewhere.exists()


def test_a_duplicated_episode_is_refused_naming_the_seed_and_the_file(finished, tmp_path, capsys):
    out, _ = _edited(finished, tmp_path, lambda lines: [lines[0], lines[0], lines[1]])
    line = refusal(capsys, main, _cli(out, "--closed_loop.episodes=3"))
    assert line == (
        f"autotraces-eval: {out}/{EPISODES_FILE} holds seed 1000 twice (lines 1 and 2); "
        "use another --output_dir or delete it."
    )
    assert not (tmp_path / "run" / "rollouts" / "seed_1002.npz").exists()  # refused before any episode


def test_an_episode_with_other_settings_after_the_first_is_refused_naming_the_setting(finished, tmp_path):
    def other_time_limit(lines):
        row = json.loads(lines[1])
        row["settings"]["episode_time_s"] = 7
        return [lines[0], json.dumps(row) + "\n"]

    _edited(finished, tmp_path, other_time_limit)
    with pytest.raises(
        EvalError, match=r"line 2 was run with other settings \(episode_time_s=7 \(this run: 6\)"
    ):
        evaluate_closed_loop(_cfg(tmp_path, "run", "constant_velocity", episodes=2))


def test_a_comparison_with_episodes_of_another_task_is_refused_before_running(finished, tmp_path):
    def other_task(lines):
        rows = [json.loads(line) for line in lines]
        return [
            json.dumps({**row, "settings": {**row["settings"], "task": "corridor"}}) + "\n" for row in rows
        ]

    other, _ = _edited(finished, tmp_path, other_task)
    with pytest.raises(EvalError, match="ran seed 1000 with {'task': 'corridor'"):
        evaluate_closed_loop(_cfg(tmp_path, "new", "straight_to_goal", episodes=2, compare_to=other))
    assert not (tmp_path / "new").exists()


@pytest.mark.parametrize("episodes", ["0", "-1", "1.5"])
def test_fewer_than_one_episode_is_refused_with_exit_status_2(tmp_path, capsys, episodes):
    out = tmp_path / "run"
    line = refusal(capsys, main, _cli(str(out), f"--closed_loop.episodes={episodes}"))
    assert line.startswith("autotraces-eval: --closed_loop.episodes") and episodes in line
    assert not out.exists()  # nothing ran, no metrics.json with 0 episodes
    refused = r"--closed_loop\.episodes must be a whole number in \[1, 100000\], got 0\."
    with pytest.raises(EvalError, match=refused):
        evaluate_closed_loop(_cfg(tmp_path, "run", "constant_velocity", episodes=0))
    with pytest.raises(ValueError, match=r"closed_loop.episodes must be a whole number in \[1, 100000\]"):
        check_closed_loop_spec(ClosedLoopSpec(episodes=0, methods=[]), [])


# Several scene families: each its own block of seeds and folder, the trained ones and the held-out one.


@pytest.mark.slow
def test_several_tasks_each_run_their_own_block_into_their_folder_with_a_summary(tmp_path, capsys):
    from lerobot_autotraces.eval.closed_loop import evaluate_closed_loop_tasks

    still = _cfg(tmp_path, "still", "constant_velocity", task=None, tasks="corridor,office", episodes=2)
    evaluate_closed_loop_tasks(still)
    summary = evaluate_closed_loop_tasks(
        _cfg(tmp_path, "straight", "straight_to_goal", task=None, tasks=["corridor", "office"], episodes=2,
             compare_to=str(tmp_path / "still"))
    )  # fmt: skip
    assert summary["tasks"] == ["corridor", "office"] and list(summary["results"]) == ["corridor", "office"]
    for task in ("corridor", "office"):
        result = summary["results"][task]
        assert result["task"] == task and result["seeds"] == [1000, 1001]
        rows = [json.loads(line) for line in (tmp_path / "straight" / task / EPISODES_FILE).open()]
        assert {row["settings"]["task"] for row in rows} == {task}
        # Paired with the other method's run of the same family, never another family's.
        assert result["comparison"]["to"] == str(tmp_path / "still" / task)
        assert result["comparison"]["metrics"]["success"]["n"] == 2
    # The same seeds, other families: other scenes.
    corridor, office = (
        summary["results"][t]["metrics"]["path_length_ratio"]["mean"] for t in ("corridor", "office")
    )
    assert corridor != office
    on_disk = json.loads((tmp_path / "straight" / "summary.json").read_text())
    assert on_disk["results"]["office"]["metrics"] == summary["results"]["office"]["metrics"]
    table = (tmp_path / "straight" / "summary.md").read_text()
    assert "| corridor | 2 |" in table and "| office | 2 |" in table
    # The command line: a comma-separated list, refused with --task beside it or with an unknown family.
    out = str(tmp_path / "cli")

    def tasks(value: str) -> list[str]:
        return [
            arg
            for arg in _cli(out, f"--closed_loop.tasks={value}")
            if not arg.startswith("--closed_loop.task=")
        ]

    main(tasks("corridor,office"))
    assert json.loads((tmp_path / "cli" / "summary.json").read_text())["tasks"] == ["corridor", "office"]
    assert "not both" in refusal(capsys, main, _cli(out, "--closed_loop.tasks=corridor,office"))
    line = refusal(capsys, main, tasks("corridor,atrium"))
    assert "unknown scene families ['atrium']" in line


def _suite_families(**spec):
    from lerobot_autotraces.suites.closed_loop_suite import closed_loop_families
    from lerobot_autotraces.world.configuration_synthetic import SyntheticDataSpec

    synthetic = SyntheticDataSpec(families="corridor,plaza", held_out_family="office")
    return ClosedLoopSpec(**spec), closed_loop_families(ClosedLoopSpec(**spec), synthetic)


def test_a_suite_runs_every_trained_family_and_the_held_out_one_by_default():
    from lerobot_autotraces.suites.closed_loop_suite import closed_loop_families

    spec, families = _suite_families()
    assert families.tasks == ["corridor", "plaza", "office"] and families.trained == ["corridor", "plaza"]
    assert families.held_out == ["office"] and families.curve_tasks == ["corridor", "plaza"]
    # Without a synthetic world: `office`, as before; the older `task:` key still reads as one family.
    assert closed_loop_families(ClosedLoopSpec()).tasks == ["office"]
    assert closed_loop_families(ClosedLoopSpec(task="street")).tasks == ["street"]
    with pytest.raises(ValueError, match="give one"):
        closed_loop_families(ClosedLoopSpec(task="street", tasks=["office"]))
    with pytest.raises(ValueError, match="atrium"):
        closed_loop_families(ClosedLoopSpec(tasks="corridor,atrium"))
    # The learning curve's validation seeds are never the reported ones.
    spec, families = _suite_families(episodes=4, learning_curve_episodes=2, learning_curve_seed=1003)
    with pytest.raises(ValueError, match="overlaps the reported seeds 1000-1003"):
        check_closed_loop_spec(spec, ["autotraces-point"], families)


@pytest.mark.slow
def test_the_suite_s_closed_loop_reports_each_family_apart_with_its_pairings(tmp_path):
    from lerobot_autotraces.suites.closed_loop_suite import run_closed_loop
    from lerobot_autotraces.suites.configuration_suite import BenchmarkConfig

    spec, families = _suite_families(
        tasks=["corridor", "office"], episodes=2, trained_episodes=1, episode_time_s=3, batch_size=2,
        methods=[], references=["straight_to_goal", "constant_velocity"], compare_to="constant_velocity",
    )  # fmt: skip
    summary = run_closed_loop(spec, {}, tmp_path, BenchmarkConfig(), families)
    assert summary["trained_families"] == ["corridor", "plaza"] and summary["held_out_families"] == ["office"]
    runs = summary["tasks"]
    assert list(runs) == ["corridor", "office"]
    assert runs["corridor"]["straight_to_goal"]["seeds"] == [1000]  # trained_episodes
    assert runs["office"]["straight_to_goal"]["seeds"] == [1000, 1001]
    for task in ("corridor", "office"):
        assert runs[task]["straight_to_goal"]["comparison"]["to"] == str(
            tmp_path / task / "constant_velocity"
        )
        for name in ("straight_to_goal", "constant_velocity"):
            assert (tmp_path / task / name / "metrics.json").is_file()
    report = (tmp_path / "closed_loop.md").read_text()
    assert (
        "Trained on (the suite's synthetic world): `corridor`, `plaza`; held out, never trained on: `office`"
        in report
    )
    assert "## `corridor` (trained on): 1 episode, seed 1000" in report
    assert "## `office` (held out, never trained on): 2 episodes, seeds 1000-1001" in report
    assert report.count("| straight_to_goal |") == 4  # a metrics row and a paired row per family


def test_closed_loop_seeds_a_recording_was_made_with_are_refused_before_anything_runs(tmp_path):
    from lerobot_autotraces.suites.benchmark import run_benchmark
    from lerobot_autotraces.suites.configuration_suite import BenchmarkConfig, MethodSpec
    from lerobot_autotraces.world.configuration_synthetic import SyntheticDataSpec
    from lerobot_autotraces.world.scenes import corpus_scene_seed

    synthetic = SyntheticDataSpec(families="corridor,plaza,street", episodes=4, held_out_episodes=2, seed=0)
    recorded = corpus_scene_seed(0, 2)  # the third recording of the training world: a `street` scene

    def suite(**spec) -> BenchmarkConfig:
        closed = ClosedLoopSpec(methods=[], references=["straight_to_goal"], **spec)
        point = MethodSpec(name="point", learning_curve=True, train_args=["--policy.type=act"])
        return BenchmarkConfig(
            name="s", synthetic=synthetic, output_dir=str(tmp_path), methods=[point], closed_loop=closed
        )

    with pytest.raises(ValueError, match=rf"seed {recorded} .*recording raw/scenes recording 2 \(street\)"):
        run_benchmark(suite(seed=recorded - 1, episodes=4))
    assert not (tmp_path / "raw").exists() and not (tmp_path / "data").exists()  # refused before the world
    held_out = corpus_scene_seed(1000, 1)  # the held-out world is seeded with seed + 1000
    with pytest.raises(
        ValueError, match=rf"learning curve: seed {held_out} .*raw/held_out_scene recording 1"
    ):
        run_benchmark(suite(learning_curve_episodes=2, learning_curve_seed=held_out))
    # A world already built: its manifest's scene seeds are refused too, naming the file.
    manifest = tmp_path / "raw" / "held_out_scene" / "world_manifest.json"
    manifest.parent.mkdir(parents=True)
    manifest.write_text(json.dumps({"files": [{"file": "office_00007.bag", "scene_seed": 1005}]}))
    with pytest.raises(
        ValueError, match=r"seed 1005 \(of seeds 1000-1019\).*raw/held_out_scene/office_00007.bag"
    ):
        run_benchmark(suite())
    assert not (tmp_path / "data").exists()
