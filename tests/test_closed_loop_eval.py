"""`autotraces-eval --closed_loop=true`: seeded episodes, metrics with intervals, resumable, paired."""

import json
import logging
import shutil

import pytest

from lerobot_autotraces.eval.closed_loop import EPISODES_FILE, HIGHER_IS_BETTER, evaluate_closed_loop
from lerobot_autotraces.eval.closed_loop_suite import ClosedLoopSpec, check_closed_loop_spec
from lerobot_autotraces.eval.evaluate import EvalConfig, main
from lerobot_autotraces.eval.metrics import EvalError

from .refusals import refusal


def _cfg(tmp_path, name: str, baseline: str, **overrides) -> EvalConfig:
    settings = dict(
        baseline=baseline,
        closed_loop=True,
        task="office",
        episodes=3,
        batch_size=2,
        episode_time_s=6,
        output_dir=str(tmp_path / name),
        bootstrap_resamples=200,
    )
    return EvalConfig(**{**settings, **overrides})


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


def test_the_same_seeds_give_the_same_episodes_and_a_rerun_resumes(tmp_path):
    first = evaluate_closed_loop(_cfg(tmp_path, "a", "constant_velocity", episodes=2))
    again = evaluate_closed_loop(_cfg(tmp_path, "b", "constant_velocity", episodes=2))
    assert first["metrics"] == again["metrics"]
    resumed = evaluate_closed_loop(_cfg(tmp_path, "a", "constant_velocity", episodes=3))
    lines = (tmp_path / "a" / EPISODES_FILE).read_text().splitlines()
    assert len(lines) == 3 and resumed["episodes"] == 3
    with pytest.raises(EvalError, match="other settings"):
        evaluate_closed_loop(_cfg(tmp_path, "a", "constant_velocity", episodes=3, episode_time_s=7))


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
    settings = ["--task=office", "--episodes=2", "--batch_size=2", "--episode_time_s=6"]
    return ["--closed_loop=true", "--baseline=constant_velocity", *settings, f"--output_dir={out}", *extra]


@pytest.mark.parametrize("tear", ["mid-json", "no-newline"])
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


def test_a_duplicated_episode_is_refused_naming_the_seed_and_the_file(finished, tmp_path, capsys):
    out, _ = _edited(finished, tmp_path, lambda lines: [lines[0], lines[0], lines[1]])
    line = refusal(capsys, main, _cli(out, "--episodes=3"))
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
    line = refusal(capsys, main, _cli(str(out), f"--episodes={episodes}"))
    assert line.startswith("autotraces-eval: --episodes") and episodes in line
    assert not out.exists()  # nothing ran, no metrics.json with 0 episodes
    with pytest.raises(EvalError, match="episodes=0"):
        evaluate_closed_loop(_cfg(tmp_path, "run", "constant_velocity", episodes=0))
    with pytest.raises(ValueError, match="closed_loop.episodes=0"):
        check_closed_loop_spec(ClosedLoopSpec(episodes=0, methods=[]), [])
